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

# PPO as the authors' code runs it: run.py's argparse defaults, and the clip range cppo_agent.py
# hard-codes (docs/authors-code.md, "PPO"). The agent group (agent=curiosity|extrinsic|ext_int|random)
# sets only the reward mix and whether dones cut the return; override any of these on the command line.
agent:
  policy: ppo
  norm_rew: true        # rewards divided by the running std of their discounted sum (no mean, no clip)
  norm_adv: true        # advantages to mean 0, std 1, once per update over the whole batch
  gamma: 0.99
  gae_lambda: 0.95
  lr: 1.0e-4            # Adam, no gradient clipping
  clip_coef: 0.1
  ent_coef: 0.001
  vf_coef: 1.0          # multiplies 0.5 * MSE, no value clipping
  update_epochs: 3      # the paper's Figure 2 setting (its appendix: 6 for Mario scaling, 8 for the maze)
  num_minibatches: 8    # minibatches are whole env segments: 128 envs / 8 = 16 envs x 128 steps each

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
# cores / N torch threads and env workers (curiosity/cores.py: share_machine).
hydra:
  # Hydra's default output directories are named to the second, so two launches at once would share
  # one (and each other's outcome.json files); microseconds and the launching process keep them apart.
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}-${pid:}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}-${pid:}
  callbacks:
    sweep:           # multiruns: one MLflow parent run per sweep, and a summary of failed jobs at the end
      _target_: curiosity.sweep.SweepCallback
