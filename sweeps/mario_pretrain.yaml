# Mario generalisation, step 1 of 2: pre-train RF and IDF curiosity on level 1-1.
# Run:      python run.py -cd sweeps -cn mario_pretrain               (2 feats x 3 seeds = 6 jobs), then mario_transfer
# Laptop:   python run.py -cd sweeps -cn mario_pretrain scale=laptop  (and the same scale for mario_transfer)
# Preview:  python run.py -cd sweeps -cn mario_pretrain dry_run=true
# Feeds the generalisation figure through mario_transfer (these runs are what it fine-tunes).
# As in the paper's appendix: batch-norm features (less covariate shift between levels), 6 epochs.
defaults:
  - config
  - override env: mario
  - _self_
env:
  level: "1-1"
feat:
  batchnorm: true
agent:
  update_epochs: 6
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      feat: rf,idf
      seed: 0,1,2
