# Haustra server Deployment. Sessions are stateful and live in one replica's memory: with more
# than one replica, route by the haustra-session-id metadata (consistent hashing, see
# deploy/README.md) instead of the Service's per-connection balancing.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: haustra
  labels:
    app.kubernetes.io/name: haustra
    app.kubernetes.io/component: server
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: haustra
      app.kubernetes.io/component: server
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: haustra
        app.kubernetes.io/component: server
    spec:
      automountServiceAccountToken: false
      # Longer than the server's shutdown grace (30 s) so streams drain before SIGKILL.
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: haustra
          image: haustra:0.1.0  # set to your registry's image
          imagePullPolicy: IfNotPresent
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
          env:
            - name: POD_NAMESPACE
              valueFrom:
                fieldRef:
                  fieldPath: metadata.namespace
            - name: HAUSTRA_LISTEN
              value: "0.0.0.0:50051"
            - name: HAUSTRA_SERVER_TLS_CERT
              value: /etc/haustra/tls/tls.crt
            - name: HAUSTRA_SERVER_TLS_KEY
              value: /etc/haustra/tls/tls.key
            # Callers identify with a client certificate from this CA or a bearer token.
            - name: HAUSTRA_TLS_CLIENT_CA
              value: /etc/haustra/tls/ca.crt
            - name: HAUSTRA_TOKENS_FILE
              value: /etc/haustra/tokens/tokens
            # For the probes' `haustra health` (dials 127.0.0.1; the certificate names the Service).
            - name: HAUSTRA_TLS_CA
              value: /etc/haustra/tls/ca.crt
            - name: HAUSTRA_TLS_SERVER_NAME
              value: haustra.$(POD_NAMESPACE).svc
          # gRPC health (grpc.health.v1) through `haustra health`, over the server's TLS. The
          # kubelet's built-in `grpc:` probe cannot speak TLS (Kubernetes docs: built-in gRPC
          # probes "do not support any authentication parameters (like TLS)"); deploy/k8s/mesh
          # switches to it where a service mesh terminates mTLS and the pod serves plain text.
          readinessProbe:
            exec:
              command: ["haustra", "health", "--server", "127.0.0.1:50051"]
            initialDelaySeconds: 3
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          livenessProbe:
            exec:
              command: ["haustra", "health", "--server", "127.0.0.1:50051"]
            initialDelaySeconds: 15
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          # Sizing: one session at 5 fps keeps about 0.1 CPU and 40 MiB busy in the BAM pipeline
          # (VGA frames), so 2 CPU / 1 GiB carries ~16 sessions with headroom.
          # TODO(lead): replace with tests/bench figures (CPU-seconds per frame, RSS per session).
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tls
              mountPath: /etc/haustra/tls
              readOnly: true
            - name: tokens
              mountPath: /etc/haustra/tokens
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        # Server certificate, key and the CA (kubernetes.io/tls + ca.crt, as cert-manager writes).
        - name: tls
          secret:
            secretName: haustra-tls
            defaultMode: 0440
            items:
              - key: tls.crt
                path: tls.crt
              - key: tls.key
                path: tls.key
              - key: ca.crt
                path: ca.crt
        # "token identity" lines. The kubelet refreshes the file when the Secret changes; send
        # SIGHUP to reload (kubectl exec deploy/haustra -- kill -HUP 1).
        - name: tokens
          secret:
            secretName: haustra-tokens
            defaultMode: 0440
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
