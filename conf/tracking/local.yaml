# tracking=local (default): embedded MLflow. $MLFLOW_TRACKING_URI wins; otherwise uri, and when that is
# null, sqlite:///<cwd>/mlflow.db with artifacts in <cwd>/mlruns/<experiment> (MLflow's own default),
# so `mlflow ui` started in the same directory shows every run.
uri: null
experiment: curiosity
