# kubectl apply -k deploy/   (after creating the Secrets: deploy/README.md, "Kubernetes")
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: crowdtrack
resources:
  - k8s/namespace.yaml
  - k8s/stream.yaml
  - k8s/router.yaml
  - k8s/merger.yaml
  - k8s/ingest.yaml
  - k8s/tracker.yaml
  - k8s/spares.yaml
configMapGenerator:
  # the router's TLS, authentication and access control: the same file as on hosts
  - name: crowdtrack-router
    files:
      - zenoh-router.json5
generatorOptions:
  disableNameSuffixHash: true
