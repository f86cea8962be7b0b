# python run.py [env=atari env.game=<Game>] [feat=rf|idf|vae|pixels] [agent=curiosity|extrinsic|ext_int]
#               [scale=paper|laptop|smoke] [seed=N] [device=auto|cpu|cuda]
# Groups mirror the code: env -> curiosity/envs, feat -> curiosity/features.py, agent -> ppo.py and
# reward.py, scale -> the trainer's budget, tracking -> curiosity/tracking.py.
# The typed schema of every key is curiosity/config.py.
defaults:
  - base_config
  - _self_          # first: the groups below (scale presets especially) override these values
  - env: atari
  - feat: rf
  - agent: curiosity
  - scale: paper
  - tracking: local
  - override hydra/launcher: joblib   # multirun jobs in parallel on this machine (hydra/launcher=basic: one by one)

seed: 0
device: auto
threads: 0
env_workers: -1
checkpoint_minutes: 5.0
progress: true
dry_run: false
video:
  enabled: true
  max_steps: 1000

# joblib runs one job per core at once (hydra.launcher.n_jobs=N for N); each job then gets
# cores / N torch threads and env workers (curiosity/sweep.py: share_machine).
hydra:
  callbacks:
    sweep:           # multiruns: one MLflow parent run per sweep, and a summary of failed jobs at the end
      _target_: curiosity.sweep.SweepCallback
