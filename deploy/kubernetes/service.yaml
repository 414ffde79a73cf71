# The replicas for a gRPC-aware balancer. Headless (no cluster IP): a balancer or a client with
# gRPC's round_robin policy sees every ready pod and spreads sessions per stream; kube-proxy's
# ClusterIP would balance per connection, pinning every session of a client to one pod.
apiVersion: v1
kind: Service
metadata:
  name: foresight
  labels:
    app.kubernetes.io/name: foresight
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: foresight
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
