# Two Services: `haustra` is the stable name clients and the TLS certificate use;
# `haustra-replicas` is headless, so a session-aware proxy (Envoy ring hash, deploy/README.md)
# sees every replica's address and can keep a session on its replica.
apiVersion: v1
kind: Service
metadata:
  name: haustra
  labels:
    app.kubernetes.io/name: haustra
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: haustra
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
---
apiVersion: v1
kind: Service
metadata:
  name: haustra-replicas
  labels:
    app.kubernetes.io/name: haustra
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/name: haustra
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
