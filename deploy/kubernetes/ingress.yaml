# For clusters running ingress-nginx: gRPC to the replicas, balanced per stream, with timeouts
# that keep quiet sessions open (the same settings as deploy/nginx/grpc-proxy.conf). ingress-nginx
# follows the Service's endpoints, so replicas that come and go are picked up.
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: foresight
  labels:
    app.kubernetes.io/name: foresight
  annotations:
    nginx.ingress.kubernetes.io/backend-protocol: "GRPC"
    nginx.ingress.kubernetes.io/load-balance: "ewma"
    nginx.ingress.kubernetes.io/proxy-body-size: "0"
    nginx.ingress.kubernetes.io/proxy-read-timeout: "3600"
    nginx.ingress.kubernetes.io/proxy-send-timeout: "3600"
    nginx.ingress.kubernetes.io/server-snippet: |
      client_body_timeout 1h;
spec:
  ingressClassName: nginx
  # Clients reach the service over TLS only; the certificate is a Secret of type kubernetes.io/tls.
  tls:
    - hosts:
        - foresight.example.internal
      secretName: foresight-tls
  rules:
    - host: foresight.example.internal
      http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service:
                name: foresight
                port:
                  name: grpc
