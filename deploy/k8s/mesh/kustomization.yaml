# Variant for a service mesh that terminates mutual TLS in a sidecar (Istio, Linkerd): the pod
# serves plain text on its own address, so the kubelet's built-in gRPC probes can reach it.
# Only inside such a mesh: the plain-text port must not be reachable around the sidecar.
#   kubectl apply -k deploy/k8s/mesh
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ..
patches:
  - path: deployment-patch.yaml
    target:
      kind: Deployment
      name: haustra
