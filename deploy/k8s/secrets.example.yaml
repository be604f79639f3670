# Shape of the two Secrets the Deployment mounts. NOT applied by kustomization.yaml and holding
# no real material: create them from files instead (deploy/README.md), e.g.
#   kubectl -n haustra create secret generic haustra-tls \
#     --from-file=tls.crt=server.crt --from-file=tls.key=server.key --from-file=ca.crt=ca.crt
#   kubectl -n haustra create secret generic haustra-tokens --from-file=tokens=tokens
# or let cert-manager write haustra-tls (its Certificate secrets carry tls.crt, tls.key, ca.crt).
apiVersion: v1
kind: Secret
metadata:
  name: haustra-tls
type: kubernetes.io/tls
stringData:
  tls.crt: "-----BEGIN CERTIFICATE----- (server certificate chain) -----END CERTIFICATE-----"
  tls.key: "(server private key)"
  ca.crt: "-----BEGIN CERTIFICATE----- (CA of clients and of the server) -----END CERTIFICATE-----"
---
apiVersion: v1
kind: Secret
metadata:
  name: haustra-tokens
type: Opaque
stringData:
  tokens: |
    # token identity   (tokens of at least 16 characters: openssl rand -hex 32)
    (token) (identity)
