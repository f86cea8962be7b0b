# Roboschool Juggling (PyBullet): pure curiosity, no extrinsic reward; the paper's Juggling figure.
# Run:      python run.py -cd sweeps -cn juggling                  (2 feats x 3 seeds = 6 jobs)
# Laptop:   python run.py -cd sweeps -cn juggling scale=laptop   (32 envs x 128 steps, 30 updates)
# Preview:  python run.py -cd sweeps -cn juggling dry_run=true
# Feeds the Juggling figure (bounces.png: bounces on the paddle per episode vs frames; rollout_bounces.png:
#           per env and rollout) and the gameplay videos: python -m analysis <juggling sweep> --out juggling/
# The paper's settings for this family (its appendix): 32 envs, 128-step rollouts, 6 epochs; no
# extrinsic reward in training (agent=curiosity). The budget is the scale preset's (scale=paper: 1e8
# agent steps, the authors' default; frames = agent steps, one rendered frame each).
defaults:
  - config
  - paper_env: Juggling   # env=juggling at the paper's settings for the family (curiosity/config.py)
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      feat: rf,idf
      seed: 0,1,2
