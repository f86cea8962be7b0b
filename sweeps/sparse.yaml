# The sparse-reward table: extrinsic only vs extrinsic + intrinsic (coefficients 1 and 0.01, with
# dones) on the five sparse-reward Atari games.
# Run:      python run.py -cd sweeps -cn sparse                (5 games x 2 agents x 3 seeds = 30 jobs)
# Laptop:   python run.py -cd sweeps -cn sparse scale=laptop
# Preview:  python run.py -cd sweeps -cn sparse dry_run=true
# Feeds the table of mean +- standard error of the extrinsic return at the end of the budget.
defaults:
  - config
  - override env: atari_sparse5
  - _self_
hydra:
  sweeper:
    params:
      agent: extrinsic,ext_int
      seed: 0,1,2
