# python run.py [env=atari env.game=<Game>] [feat=rf|idf|vae|pixels] [agent=curiosity|extrinsic|ext_int]
#               [scale=paper|laptop|smoke] [seed=N] [device=auto|cpu|cuda]
# Groups mirror the code: env -> curiosity/envs, feat -> curiosity/algo/features/<kind>.py, agent -> ppo.py and
# reward.py, scale -> the trainer's budget, tracking -> curiosity/run/store.py and tracker.py.
# The typed schema of every key is curiosity/config.py.
defaults:
  - base_config
  - _self_          # first: the groups below override the schema's defaults
  - env: atari
  - feat: rf
  - agent: curiosity
  - scale: paper
  - tracking: local
  - override hydra/launcher: joblib   # multirun jobs in parallel on this machine (hydra/launcher=basic: one by one)

# Every default is the typed schema's (curiosity/config.py); the files of each group set only what
# their option changes, so the run_key rule, which compares a key with its schema default, sees the
# same default that composes (tests/test_config.py checks both).

# joblib runs one job per core at once (hydra.launcher.n_jobs=N for N); each job then gets
# cores / N torch threads and env workers (curiosity/study/cores.py: share_machine).
hydra:
  # Hydra's default output directories are named to the second, so two launches at once would share
  # one (and each other's outcome.json files); microseconds and the launching process keep them apart.
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}-${pid:}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}-${pid:}
  callbacks:
    sweep:           # multiruns: one MLflow parent run per sweep, and a summary of failed jobs at the end
      _target_: curiosity.study.sweep.SweepCallback
