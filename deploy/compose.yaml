# Haustra server plus a replay job against it, over mutual TLS, on one machine.
#   deploy/make-dev-certs.sh                 # once: dev CA, server/client certificates, a token
#   docker compose -f deploy/compose.yaml up --build --abort-on-container-exit replay
# The server publishes its port on the host's loopback only. Certificates and tokens are
# mounted read-only from deploy/tls/ (never baked into the image).
name: haustra

x-hardening: &hardening
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  tmpfs: [/tmp]

services:
  server:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: haustra:dev
    <<: *hardening
    init: true
    environment:
      HAUSTRA_LISTEN: 0.0.0.0:50051
      HAUSTRA_SERVER_TLS_CERT: /etc/haustra/tls/tls.crt
      HAUSTRA_SERVER_TLS_KEY: /etc/haustra/tls/tls.key
      # Client certificates signed by this CA, or a bearer token, identify callers.
      HAUSTRA_TLS_CLIENT_CA: /etc/haustra/tls/ca.crt
      HAUSTRA_TOKENS_FILE: /etc/haustra/tokens/tokens
      # For the image's HEALTHCHECK (`haustra health` dials 127.0.0.1, the certificate names localhost).
      HAUSTRA_TLS_CA: /etc/haustra/tls/ca.crt
      HAUSTRA_TLS_SERVER_NAME: localhost
    volumes:
      - ./tls/server:/etc/haustra/tls:ro
      - ./tls/tokens:/etc/haustra/tokens:ro
    ports:
      - "127.0.0.1:50051:50051"
    # Sized like one Kubernetes replica (deploy/k8s/deployment.yaml).
    cpus: 2
    mem_limit: 2g
    healthcheck:
      test: ["CMD", "haustra", "health", "--server", "127.0.0.1:50051"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 10s

  replay:
    image: haustra:dev
    <<: *hardening
    depends_on:
      server:
        condition: service_healthy
    restart: "no"
    environment:
      # The job's identity is its client certificate (CN=replay); it could use the token instead:
      # HAUSTRA_TOKEN: "@/etc/haustra/tls/token"
      HAUSTRA_TLS_CA: /etc/haustra/tls/ca.crt
      HAUSTRA_TLS_CERT: /etc/haustra/tls/client.crt
      HAUSTRA_TLS_KEY: /etc/haustra/tls/client.key
      HAUSTRA_TLS_SERVER_NAME: server
    volumes:
      - ./tls/client:/etc/haustra/tls:ro
    entrypoint: ["/bin/sh", "-c"]
    # Renders the default phantom sequence, then streams it to the server.
    command:
      - >-
        haustra synth --out /tmp/phantom &&
        haustra replay /tmp/phantom --server server:50051 --out /tmp/replay
