# The merger: resolves border conflicts, hands targets between tiles, publishes the track
# stream. Its checkpoint on a volume lets a restarted merger resume after its last frame.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crowdtrack-merger
  namespace: crowdtrack
  labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: merger}
spec:
  replicas: 1
  strategy: {type: Recreate}  # never two mergers on one stream
  selector:
    matchLabels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: merger}
  template:
    metadata:
      labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: merger}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, fsGroup: 10001}
      containers:
        - name: merger
          image: crowdtrack:0.1
          args: ["merger", "--stream", "$(STREAM)", "--tiles", "$(TILES)",
                 "--config", "/etc/crowdtrack/stream/tracker.toml",
                 "--checkpoint", "/var/lib/crowdtrack/merger.ckpt",
                 "--zenoh-config", "/etc/crowdtrack/client/merger.json5"]
          envFrom:
            - configMapRef: {name: crowdtrack-stream}
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: stream, mountPath: /etc/crowdtrack/stream, readOnly: true}
            - {name: client, mountPath: /etc/crowdtrack/client, readOnly: true}
            - {name: ca, mountPath: /etc/crowdtrack/tls, readOnly: true}
            - {name: state, mountPath: /var/lib/crowdtrack}
      volumes:
        - name: stream
          configMap: {name: crowdtrack-stream}
        - name: client
          secret: {secretName: crowdtrack-clients}
        - name: ca
          secret: {secretName: crowdtrack-ca}
        - name: state
          persistentVolumeClaim: {claimName: crowdtrack-merger-state}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: crowdtrack-merger-state
  namespace: crowdtrack
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests: {storage: 1Gi}
