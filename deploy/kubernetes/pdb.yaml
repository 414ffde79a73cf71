# Voluntary disruptions (node drains, cluster upgrades) take one replica at a time, so the
# sessions it drains always have another replica to resume on.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: foresight
  labels:
    app.kubernetes.io/name: foresight
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: foresight
