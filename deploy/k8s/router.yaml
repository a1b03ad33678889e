# The zenoh router every service connects to (explicit endpoint, no multicast), with
# deploy/zenoh-router.json5: TLS, user/password authentication and access control.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crowdtrack-router
  namespace: crowdtrack
  labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: router}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: router}
  template:
    metadata:
      labels: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: router}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: router
          image: crowdtrack:0.1
          args: ["router", "--zenoh-config", "/etc/crowdtrack/router/zenoh-router.json5"]
          ports:
            - {name: zenoh, containerPort: 7447, protocol: TCP}
          resources:
            requests: {cpu: 500m, memory: 256Mi}
            limits: {memory: 1Gi}
          volumeMounts:
            - {name: config, mountPath: /etc/crowdtrack/router, readOnly: true}
            - {name: tls, mountPath: /etc/crowdtrack/tls, readOnly: true}
            - {name: users, mountPath: /etc/crowdtrack/users.txt, subPath: users.txt,
               readOnly: true}
      volumes:
        - name: config
          configMap: {name: crowdtrack-router}
        - name: tls
          secret: {secretName: crowdtrack-tls}
        - name: users
          secret: {secretName: crowdtrack-users}
---
apiVersion: v1
kind: Service
metadata:
  name: crowdtrack-router
  namespace: crowdtrack
spec:
  selector: {app.kubernetes.io/name: crowdtrack, app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP}
