# @package _global_
# scale=smoke: seconds; for tests. Two tiny updates, no video, the envs stepped in the trainer's
# process (starting env worker processes would take longer than its 256 steps). Four minibatches of
# 2 envs, so that it also runs on 2 or 4 ranks (torchrun --nproc-per-node 2 run.py scale=smoke).
scale:
  name: smoke
  num_envs: 8
  num_steps: 16
  total_steps: 256
  obs_norm_steps: 200
agent:
  num_minibatches: 4
checkpoint_minutes: 0.0
env_workers: 0
video:
  enabled: false
