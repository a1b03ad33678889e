# Spare tracker workers (no --tile, no --share): idle until the merger gives one a dead
# worker's tiles, or, on joining a running stream, some of the busiest worker's. Scale
# them freely: kubectl -n crowdtrack scale deployment crowdtrack-spare --replicas=2
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crowdtrack-spare
  namespace: crowdtrack
  labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: spare}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: spare}
  template:
    metadata:
      labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: spare}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: tracker
          image: crowdtrack:0.1
          args: ["tracker", "--stream", "$(STREAM)", "--tiles", "$(TILES)",
                 "--config", "/etc/crowdtrack/stream/tracker.toml",
                 "--zenoh-config", "/etc/crowdtrack/client/tracker.json5"]
          envFrom:
            - configMapRef: {name: crowdtrack-stream}
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {memory: 8Gi}
          volumeMounts:
            - {name: stream, mountPath: /etc/crowdtrack/stream, readOnly: true}
            - {name: client, mountPath: /etc/crowdtrack/client, readOnly: true}
            - {name: ca, mountPath: /etc/crowdtrack/tls, readOnly: true}
      volumes:
        - name: stream
          configMap: {name: crowdtrack-stream}
        - name: client
          secret: {secretName: crowdtrack-clients}
        - name: ca
          secret: {secretName: crowdtrack-ca}
