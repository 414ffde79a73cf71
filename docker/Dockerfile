# Foresight planning server: multi-stage build on Debian 12, non-root runtime with a health check.
#   podman build -f docker/Dockerfile -t foresight .      (or docker build)
# The build fetches three.js from the npm registry (for the replay report). Behind a TLS-inspecting
# proxy, pass its CA certificate(s) as a build secret; it is used for that step only and is not
# stored in any layer:
#   podman build --secret id=extra_ca,src=/path/to/ca.pem -f docker/Dockerfile -t foresight .
FROM debian:bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends \
      build-essential cmake ninja-build pkg-config ca-certificates \
      libeigen3-dev liboctomap-dev libfcl-dev \
      libprotobuf-dev protobuf-compiler libgrpc++-dev libgrpc-dev protobuf-compiler-grpc grpc-proto \
      libcli11-dev nlohmann-json3-dev libspdlog-dev zlib1g-dev npm \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN --mount=type=secret,id=extra_ca,required=false \
    if [ -s /run/secrets/extra_ca ]; then export NODE_EXTRA_CA_CERTS=/run/secrets/extra_ca; fi \
 && cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DFORESIGHT_BUILD_TESTS=OFF \
 && cmake --build /build -j"$(nproc)" --target foresight foresight-server \
 && install -D -m 0755 /build/client/foresight /opt/foresight/bin/foresight \
 && install -D -m 0755 /build/server/foresight-server /opt/foresight/bin/foresight-server \
 && mkdir -p /opt/foresight/share && cp -r scenes /opt/foresight/share/scenes \
 && /opt/foresight/bin/foresight synth --out /opt/foresight/share/library --seed 1 \
 && /opt/foresight/bin/foresight train --library /opt/foresight/share/library/compound \
      --out /opt/foresight/share/models/synthetic.fsb --seed 1

FROM debian:bookworm-slim AS runtime
RUN apt-get update && apt-get install -y --no-install-recommends \
      libgrpc++1.51 libprotobuf32 liboctomap1.9 libfcl0.7 libspdlog1.10 zlib1g \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin foresight \
 && mkdir -p /var/lib/foresight/models
COPY --from=build /opt/foresight /opt/foresight
RUN cp /opt/foresight/share/models/*.fsb /var/lib/foresight/models/ \
 && chown -R foresight:foresight /var/lib/foresight
USER 10001:10001
EXPOSE 50051
VOLUME ["/var/lib/foresight/models"]
# TLS material is mounted at run time, never baked in: tls.crt (naming the hosts clients use and
# localhost, for the health check), tls.key and ca.crt (the CA that signed tls.crt) in
# /run/secrets/foresight. Optional: FORESIGHT_TLS_CLIENT_CA (mutual TLS), FORESIGHT_TOKEN_FILE.
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["/opt/foresight/bin/foresight", "probe", "--server", "localhost:50051", \
       "--tls-ca", "/run/secrets/foresight/ca.crt"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["/opt/foresight/bin/foresight-server"]
CMD ["--models", "/var/lib/foresight/models", "--scenes", "/opt/foresight/share/scenes", \
     "--listen", "0.0.0.0:50051", "--tls-cert", "/run/secrets/foresight/tls.crt", \
     "--tls-key", "/run/secrets/foresight/tls.key"]
