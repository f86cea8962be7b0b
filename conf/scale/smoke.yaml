# @package _global_
# scale=smoke: seconds; for tests. Two tiny updates, no video, the envs stepped in the trainer's
# process (starting env worker processes would take longer than its 256 steps).
scale:
  name: smoke
  num_envs: 8
  num_steps: 16
  total_steps: 256
  obs_norm_steps: 200
checkpoint_minutes: 0.0
env_workers: 0
video:
  enabled: false
