# kubectl apply -k deploy/k8s   (after creating the Secrets, see secrets.example.yaml)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: haustra
resources:
  - deployment.yaml
  - service.yaml
  - pdb.yaml
