"""One run's lifecycle: the trainer, its state, its MLflow run (store, lease, checkpoints), what stops it.

Imports the algorithm (`curiosity.algo`) and the environments, never the study (`curiosity.study`).
What a run records is named in `curiosity.schema`, which the analysis reads runs through.
"""
