# tracking=server: an MLflow tracking server, for runs on several machines (SQLite must not be
# shared over a network file system). Start it on the head node, in front of PostgreSQL, with
# proxied artifacts (README, "Scaling out"); point tracking.uri at it. $MLFLOW_TRACKING_URI still wins.
uri: http://127.0.0.1:5000
experiment: curiosity
