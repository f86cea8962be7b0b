# tracking=server: an MLflow tracking server, for runs on several machines (SQLite must not be
# shared over a network file system). Start it on the head node, in front of PostgreSQL, with
# proxied artifacts (docs/clusters.md); point tracking.uri at it. $MLFLOW_TRACKING_URI still wins.
# The lease and outage settings are TrackingConfig's (curiosity/config.py).
uri: http://127.0.0.1:5000
