# Keeps one replica up through voluntary disruptions (node drains): sessions on a drained
# replica end, the others continue.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: haustra
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: haustra
      app.kubernetes.io/component: server
