# What every service of one stream must agree on (docs/PIPELINE.md): the stream's name,
# its tiling, the number of tracker workers (the StatefulSet's replicas in tracker.yaml)
# and the tracker configuration; ingest's source and halo margin.
apiVersion: v1
kind: ConfigMap
metadata:
  name: crowdtrack-stream
  namespace: crowdtrack
data:
  STREAM: "gate-a"
  TILES: "4x4"
  WORKERS: "8"
  SOURCE: "rtsp://camera.example/gate-a"
  MARGIN: "160"
  tracker.toml: |
    # the tracker configuration (crowdtrack track --config; keys and bounds: crowdtrack.tracking.config); empty: the defaults
