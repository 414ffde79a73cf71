# foresight-server replicas. Each planning session is one gRPC stream on one replica; a replica
# that is drained (rollout, node drain, scale-down) ends its sessions at a tick boundary with a
# resumable UNAVAILABLE, and clients continue them on another replica from their pose history.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: foresight
  labels:
    app.kubernetes.io/name: foresight
spec:
  replicas: 3
  selector:
    matchLabels:
      app.kubernetes.io/name: foresight
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 1
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: foresight
    spec:
      # Longer than the drain (preStop: at most 5 s for the server to end its sessions and exit)
      # plus the endpoint propagation wait in it.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: foresight-server
          image: localhost/foresight:latest
          imagePullPolicy: IfNotPresent
          args:
            - --models=/var/lib/foresight/models
            - --scenes=/opt/foresight/share/scenes
            - --listen=0.0.0.0:50051
            # Plaintext inside the cluster behind the Ingress, which terminates TLS for clients
            # (ingress.yaml); restrict who reaches the pods with a NetworkPolicy. For TLS to the
            # pods, mount a Secret and give --tls-cert/--tls-key (and --token-file) instead; the
            # native gRPC probes below speak plaintext only, so they then become exec probes of
            # `foresight probe --server localhost:50051 --tls-ca ...`.
            - --insecure
            - --models-poll=1
            - --max-session-age=3600
          ports:
            - name: grpc
              containerPort: 50051
          # grpc.health.v1 (Kubernetes >= 1.24 probes it natively): NOT_SERVING until the models
          # are loaded, while the models volume cannot be read, and from the drain on.
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 1
          livenessProbe:
            grpc:
              port: 50051
              service: foresight.v1.PlanningService
            initialDelaySeconds: 30
            periodSeconds: 10
            failureThreshold: 6
          lifecycle:
            preStop:
              exec:
                # Drain before the kubelet's own SIGTERM: wait 2 s for the endpoint removal to
                # reach the balancers, then SIGTERM the server (NOT_SERVING, sessions end
                # resumable at their next tick) and wait for its exit (5 s at most).
                command:
                  - /bin/sh
                  - -c
                  - sleep 2; kill -TERM 1; while kill -0 1 2>/dev/null; do sleep 0.2; done
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: models
              mountPath: /var/lib/foresight/models
      volumes:
        - name: models
          persistentVolumeClaim:
            claimName: foresight-models
