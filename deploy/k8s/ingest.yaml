# Ingest: decodes the camera live (--realtime: late frames are dropped and counted) and
# publishes each tile's crop with its halo margin.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crowdtrack-ingest
  namespace: crowdtrack
  labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: ingest}
spec:
  replicas: 1
  strategy: {type: Recreate}  # one source of frames per stream
  selector:
    matchLabels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: ingest}
  template:
    metadata:
      labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: ingest}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: ingest
          image: crowdtrack:0.1
          args: ["ingest", "$(SOURCE)", "--stream", "$(STREAM)", "--tiles", "$(TILES)",
                 "--margin", "$(MARGIN)", "--realtime",
                 "--zenoh-config", "/etc/crowdtrack/client/ingest.json5"]
          envFrom:
            - configMapRef: {name: crowdtrack-stream}
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: client, mountPath: /etc/crowdtrack/client, readOnly: true}
            - {name: ca, mountPath: /etc/crowdtrack/tls, readOnly: true}
      volumes:
        - name: client
          secret: {secretName: crowdtrack-clients}
        - name: ca
          secret: {secretName: crowdtrack-ca}
