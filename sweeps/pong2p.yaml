# Two-player Pong: one curious agent on both paddles (36 joint actions), no reward at all.
# Run:      python run.py -cd sweeps -cn pong2p                (2 feats x 3 seeds = 6 jobs)
# Laptop:   python run.py -cd sweeps -cn pong2p scale=laptop
# Preview:  python run.py -cd sweeps -cn pong2p dry_run=true
# Feeds the two-player Pong figure (mean episode length, i.e. rally length, vs frames):
#           python -m analysis <pong2p sweep> --out pong2p/
defaults:
  - config
  - override env: pong2p
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      feat: rf,idf
      seed: 0,1,2
