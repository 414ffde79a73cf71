# The models volume every replica mounts: ReadWriteMany (NFS, CephFS, a cloud file store), so that
# a model uploaded through any replica is seen by all (each scans it every --models-poll s).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: foresight-models
  labels:
    app.kubernetes.io/name: foresight
spec:
  accessModes:
    - ReadWriteMany
  resources:
    requests:
      storage: 1Gi
