# The Secrets the manifests mount, with placeholders: not applied by kustomization.yaml.
# Make the real ones from files (deploy/README.md, "Kubernetes"), e.g.
#   kubectl -n crowdtrack create secret generic crowdtrack-tls \
#       --from-file=ca.pem --from-file=router-cert.pem --from-file=router-key.pem
# The router's certificate must name the router Service: crowdtrack-router,
# crowdtrack-router.crowdtrack.svc (subjectAltName DNS entries).
apiVersion: v1
kind: Secret
metadata:
  name: crowdtrack-tls  # the router's key and certificate, and the CA: the router only
  namespace: crowdtrack
type: Opaque
stringData:
  ca.pem: "-----BEGIN CERTIFICATE----- (your CA) -----END CERTIFICATE-----"
  router-cert.pem: "-----BEGIN CERTIFICATE----- (the router's) -----END CERTIFICATE-----"
  router-key.pem: "-----BEGIN PRIVATE KEY----- (the router's) -----END PRIVATE KEY-----"
---
apiVersion: v1
kind: Secret
metadata:
  name: crowdtrack-ca  # the CA alone: what every client verifies the router with
  namespace: crowdtrack
type: Opaque
stringData:
  ca.pem: "-----BEGIN CERTIFICATE----- (your CA) -----END CERTIFICATE-----"
---
apiVersion: v1
kind: Secret
metadata:
  name: crowdtrack-users  # the router's user:password dictionary (one a line)
  namespace: crowdtrack
type: Opaque
stringData:
  users.txt: |
    ingest:change-me-ingest
    tracker:change-me-tracker
    merger:change-me-merger
    viewer:change-me-viewer
---
apiVersion: v1
kind: Secret
metadata:
  name: crowdtrack-clients  # each service's zenoh client configuration (its credentials)
  namespace: crowdtrack
type: Opaque
stringData:
  ingest.json5: |
    { mode: "client", connect: { endpoints: ["tls/crowdtrack-router:7447"] },
      scouting: { multicast: { enabled: false } },
      transport: { link: { tls: { root_ca_certificate: "/etc/crowdtrack/tls/ca.pem" } },
                   auth: { usrpwd: { user: "ingest", password: "change-me-ingest" } } } }
  tracker.json5: |
    { mode: "client", connect: { endpoints: ["tls/crowdtrack-router:7447"] },
      scouting: { multicast: { enabled: false } },
      transport: { link: { tls: { root_ca_certificate: "/etc/crowdtrack/tls/ca.pem" } },
                   auth: { usrpwd: { user: "tracker", password: "change-me-tracker" } } } }
  merger.json5: |
    { mode: "client", connect: { endpoints: ["tls/crowdtrack-router:7447"] },
      scouting: { multicast: { enabled: false } },
      transport: { link: { tls: { root_ca_certificate: "/etc/crowdtrack/tls/ca.pem" } },
                   auth: { usrpwd: { user: "merger", password: "change-me-merger" } } } }
