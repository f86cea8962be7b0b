# Figure 2, ninth panel: pure curiosity on Super Mario Bros 1-1 with the four feature spaces.
# Run:      python run.py -cd sweeps -cn fig2_mario                (4 feats x 3 seeds = 12 jobs)
# Laptop:   python run.py -cd sweeps -cn fig2_mario scale=laptop   (~40 min a job on 2 cores: Mario's emulator is slow)
# Preview:  python run.py -cd sweeps -cn fig2_mario dry_run=true
# Feeds Figure 2 together with the Atari part: python -m analysis <fig2 sweep> <fig2_mario sweep> --out fig2/
defaults:
  - config
  - override env: mario
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      feat: pixels,rf,idf,vae
      seed: 0,1,2
