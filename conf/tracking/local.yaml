# tracking=local (default): embedded MLflow, the TrackingConfig defaults (curiosity/config.py). $MLFLOW_TRACKING_URI
# wins; otherwise tracking.uri, and when that is null, sqlite:///<cwd>/mlflow.db with artifacts in
# <cwd>/mlruns/<experiment> (MLflow's own default), so `mlflow ui` started in the same directory shows every run.
