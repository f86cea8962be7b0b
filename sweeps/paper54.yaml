# The paper's full pure-curiosity study: its 54 environments, one job each (48 Atari games, Mario, two-player
# Pong, Juggling, the Ant, the 3-D maze without and with the noisy TV); no extrinsic reward in training.
# Run:      python run.py -cd sweeps -cn paper54 feat=rf,idf seed=0,1,2      (54 envs x 2 feats x 3 seeds)
# Laptop:   python run.py -cd sweeps -cn paper54 scale=laptop               (54 jobs of about 5 minutes)
# Preview:  python run.py -cd sweeps -cn paper54 feat=rf,idf dry_run=true    (what is done, what it costs)
# One env:  python run.py +paper_env=Juggling feat=idf
# Feeds every family's figures at once (returns per game, bounces, distance, rooms, rally lengths) and, with
#           agent=curiosity,random, the win-rate table against a random agent: python -m analysis <sweep>
# Each job runs at the settings the paper's appendix gives its family (the `paper_env` options,
# curiosity/config.py): 128 envs x 128 steps x 3 epochs for the games; 32 envs and 6 epochs for Juggling
# and the Ant; 32 envs x 512 steps x 8 epochs with batch-norm features for the mazes. The budget is the
# scale preset's (scale=paper: 1e8 agent steps, the authors' default).
defaults:
  - config
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +paper_env: glob(*)
