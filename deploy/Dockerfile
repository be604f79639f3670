# syntax=docker/dockerfile:1
# Haustra server + CLI image. Build from the repository root:
#   docker build -f deploy/Dockerfile -t haustra:dev .
#   docker build -f deploy/Dockerfile --build-arg HAUSTRA_RUN_TESTS=1 -t haustra:dev .   # + ctest
# Both stages install their packages with deploy/install.sh, the script the README's commands
# and .ci/run use, so the image is built from the same package set as the tests.
# Certificates and tokens are never part of the image: mount them at /etc/haustra/tls and
# /etc/haustra/tokens (see deploy/README.md). deploy/Dockerfile.dockerignore keeps key and
# certificate files out of the build context.

# ---- build: compilers, -dev packages, the full build ---------------------------------------
FROM debian:12 AS build
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /src
# install.sh alone first, so the package layer stays cached while the sources change.
COPY deploy/install.sh deploy/install.sh
RUN bash deploy/install.sh && rm -rf /var/lib/apt/lists/*
COPY . .
# HAUSTRA_RUN_TESTS=1 runs deploy/test.sh (install + build + every ctest test, as .ci/run does)
# instead of a plain release build.
ARG HAUSTRA_RUN_TESTS=0
ARG JOBS=
RUN if [ "$HAUSTRA_RUN_TESTS" = "1" ]; then \
      BUILD_DIR=/src/build JOBS="${JOBS:-$(nproc)}" BUILD_TYPE=Release bash deploy/test.sh; \
    else \
      BUILD_DIR=/src/build JOBS="${JOBS:-$(nproc)}" BUILD_TYPE=Release \
        bash deploy/build.sh -DHAUSTRA_BUILD_TESTS=OFF; \
    fi \
 && mkdir -p /out \
 && install -m 0755 -s /src/build/server/haustra-server /src/build/client/haustra /out/

# ---- runtime: shared libraries only, non-root ----------------------------------------------
FROM debian:12-slim AS runtime
COPY deploy/install.sh /tmp/install.sh
RUN bash /tmp/install.sh --runtime && rm -rf /var/lib/apt/lists/* /tmp/install.sh \
 && groupadd --system --gid 10001 haustra \
 && useradd --system --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent \
      --shell /usr/sbin/nologin haustra \
 && mkdir -p /etc/haustra/tls /etc/haustra/tokens
COPY --from=build /out/haustra-server /out/haustra /usr/local/bin/

# Configuration is environment only (flags override). Server side: its own certificate and
# key (HAUSTRA_SERVER_TLS_CERT/_KEY, distinct from the client's HAUSTRA_TLS_CERT/_KEY that
# `haustra health` reads), mounted, not baked. TLS is on by default: without the mounted files the
# server refuses to start and names the missing file. For mutual TLS set
# HAUSTRA_TLS_CLIENT_CA=/etc/haustra/tls/ca.crt; for bearer tokens
# HAUSTRA_TOKENS_FILE=/etc/haustra/tokens/tokens (re-read on SIGHUP).
# Plain text off loopback needs HAUSTRA_SERVER_TLS_CERT= HAUSTRA_SERVER_TLS_KEY= and an explicit
# HAUSTRA_ALLOW_INSECURE_REMOTE=1 (the server then warns in its log).
ENV HAUSTRA_LISTEN=0.0.0.0:50051 \
    HAUSTRA_SERVER_TLS_CERT=/etc/haustra/tls/tls.crt \
    HAUSTRA_SERVER_TLS_KEY=/etc/haustra/tls/tls.key
# Client side, read by `haustra health` below (and by any `haustra` command run in the
# container): the CA that signed the server certificate and the name to check it against
# (the certificate must name it; "localhost" is in the dev certificates). With a plain-text
# server, set HAUSTRA_TLS_CA= as well. With mutual TLS and no tokens, also set
# HAUSTRA_TLS_CERT/HAUSTRA_TLS_KEY to a client certificate for the health check.
ENV HAUSTRA_TLS_CA=/etc/haustra/tls/ca.crt \
    HAUSTRA_TLS_SERVER_NAME=localhost

USER 10001:10001
EXPOSE 50051
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 \
  CMD ["haustra", "health", "--server", "127.0.0.1:50051"]
ENTRYPOINT ["haustra-server"]

LABEL org.opencontainers.image.title="haustra" \
      org.opencontainers.image.description="Haustra: colon structure from capsule endoscope video, as a gRPC service"
