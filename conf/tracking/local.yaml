# tracking=local (default): embedded MLflow. $MLFLOW_TRACKING_URI wins; otherwise uri, and when that is
# null, sqlite:///<cwd>/mlflow.db with artifacts in <cwd>/mlruns/<experiment> (MLflow's own default),
# so `mlflow ui` started in the same directory shows every run.
uri: null
experiment: curiosity
# A trainer renews its lease on the run every lease_seconds / 4; one silent for lease_seconds counts
# as dead, and a re-launched or requeued job takes the run over (README, "Checkpoints and resume");
# so a trainer that could not renew for lease_seconds (a server down that long) stops, its state in spool_dir.
lease_seconds: 120.0
# Past MLflow's own retries, an unreachable store does not stop training: metrics are buffered and
# checkpoints go to spool_dir (use a shared disk on a cluster) until it answers again, for at most
# outage_minutes (on a server, at most lease_seconds); then the run stops with its state there, and
# the same command resumes from it.
outage_minutes: 30.0
spool_dir: ~/.cache/curiosity/spool
