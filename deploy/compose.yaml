# Three foresight-server replicas sharing one models volume, behind nginx: clients use port 50051
# of the host as they would one server (every RPC works through the balancer).
#   podman build -f docker/Dockerfile -t foresight .
#   podman build -f deploy/nginx/Containerfile -t foresight-nginx deploy/nginx
#   podman-compose -f deploy/compose.yaml up -d        (or: docker compose -f ... up -d)
#   foresight replay --server 127.0.0.1:50051 --model synthetic --motion MOTION.csv
# The volume starts with the image's models (the synthetic model); models uploaded or trained
# through the balancer land in it and every replica serves them within about 2 s.
x-replica: &replica
  image: localhost/foresight:latest
  command:
    - --models=/var/lib/foresight/models
    - --scenes=/opt/foresight/share/scenes
    - --listen=0.0.0.0:50051
    # Plaintext on the compose network, which only nginx reaches (the replicas publish no port);
    # clients get TLS from nginx (deploy/nginx/nginx.conf). For TLS to the replicas too, mount
    # certificates and give --tls-cert/--tls-key instead (server/README.md, Security), with
    # grpc_pass grpcs:// in grpc-proxy.conf.
    - --insecure
    # Scan the shared volume every second for the other replicas' changes.
    - --models-poll=1
    # End sessions older than an hour at a tick boundary (clients resume them on another
    # replica), so that long sessions rebalance after a replica is added or restarted.
    - --max-session-age=3600
  volumes:
    - models:/var/lib/foresight/models
  # SIGTERM drains: NOT_SERVING, sessions end resumable at their next tick, exit within 5 s.
  stop_signal: SIGTERM
  stop_grace_period: 10s
  restart: unless-stopped

services:
  replica1: *replica
  replica2: *replica
  replica3: *replica
  balancer:
    image: localhost/foresight-nginx:latest
    ports:
      - "50051:50051"
    depends_on:
      - replica1
      - replica2
      - replica3
    restart: unless-stopped

volumes:
  models: {}
