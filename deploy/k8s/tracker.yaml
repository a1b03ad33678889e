# Tracker workers: a StatefulSet, so each pod has a stable ordinal K (crowdtrack-tracker-K)
# and serves the tiles t with t mod WORKERS = K (--share, round robin as crowdtrack run
# shares them). Keep replicas equal to WORKERS in stream.yaml. A pod that dies is
# replaced under the same name and takes the same tiles back; meanwhile the merger gives
# its tiles to a spare (spares.yaml) with their checkpoints (docs/PIPELINE.md).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: crowdtrack-tracker
  namespace: crowdtrack
  labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: tracker}
spec:
  serviceName: crowdtrack-tracker
  replicas: 8
  podManagementPolicy: Parallel  # the workers start together; none waits for another
  selector:
    matchLabels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: tracker}
  template:
    metadata:
      labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: tracker}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      affinity:  # one worker a node: the tracker's threads use every core of its host
        podAntiAffinity:
          preferredDuringSchedulingIgnoredDuringExecution:
            - weight: 100
              podAffinityTerm:
                topologyKey: kubernetes.io/hostname
                labelSelector:
                  matchLabels: {app.kubernetes.io/component: tracker}
      containers:
        - name: tracker
          image: crowdtrack:0.1
          args: ["tracker", "--stream", "$(STREAM)", "--tiles", "$(TILES)",
                 "--share", "$(POD_NAME)/$(WORKERS)",
                 "--config", "/etc/crowdtrack/stream/tracker.toml",
                 "--zenoh-config", "/etc/crowdtrack/client/tracker.json5"]
          env:
            - name: POD_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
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
---
# The StatefulSet's governing Service (headless: the workers are not connected to, they
# connect out to the router)
apiVersion: v1
kind: Service
metadata:
  name: crowdtrack-tracker
  namespace: crowdtrack
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: tracker}
  ports:
    - {name: none, port: 7447, protocol: TCP}
