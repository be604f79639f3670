# JSON patch over ../deployment.yaml: plain text (explicitly allowed and logged by the server),
# identity from bearer tokens only, native gRPC probes on port 50051.
- op: replace
  path: /spec/template/spec/containers/0/env
  value:
    - name: HAUSTRA_LISTEN
      value: "0.0.0.0:50051"
    - name: HAUSTRA_ALLOW_INSECURE_REMOTE
      value: "1"
    - name: HAUSTRA_TOKENS_FILE
      value: /etc/haustra/tokens/tokens
    - name: HAUSTRA_SERVER_TLS_CERT
      value: ""
    - name: HAUSTRA_SERVER_TLS_KEY
      value: ""
    - name: HAUSTRA_TLS_CA
      value: ""
- op: replace
  path: /spec/template/spec/containers/0/readinessProbe
  value:
    grpc:
      port: 50051
    initialDelaySeconds: 3
    periodSeconds: 10
    timeoutSeconds: 5
    failureThreshold: 3
- op: replace
  path: /spec/template/spec/containers/0/livenessProbe
  value:
    grpc:
      port: 50051
    initialDelaySeconds: 15
    periodSeconds: 20
    timeoutSeconds: 5
    failureThreshold: 3
- op: remove
  path: /spec/template/spec/volumes/0
- op: remove
  path: /spec/template/spec/containers/0/volumeMounts/0
