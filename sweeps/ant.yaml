# The Roboschool Ant (PyBullet AntBulletEnv-v0, from pixels): pure curiosity, no extrinsic reward;
# the paper judged it by its videos (walking-like behaviour emerges).
# Run:      python run.py -cd sweeps -cn ant                     (2 feats x 3 seeds = 6 jobs)
# Laptop:   python run.py -cd sweeps -cn ant scale=laptop        (32 envs x 128 steps, 30 updates)
# Preview:  python run.py -cd sweeps -cn ant dry_run=true
# Feeds distance.png (distance along the track per episode vs frames), displacement.png (from the start,
#           any direction), episode_lengths.png and the videos: python -m analysis <ant sweep> --out ant/
# The paper's settings for this family (its appendix): 32 envs, 128-step rollouts, 6 epochs; no
# extrinsic reward in training (agent=curiosity). The budget is the scale preset's (scale=paper: 1e8
# agent steps, the authors' default; frames = agent steps, one rendered frame each). The video is how
# to see whether it walks.
defaults:
  - config
  - paper_env: Ant   # env=ant at the paper's settings for the family (curiosity/config.py)
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      feat: rf,idf
      seed: 0,1,2
