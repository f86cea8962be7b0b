# @package _global_
# scale=paper (default): the paper's Atari setting. 128 envs x 128 steps, 1e8 agent steps (4e8 frames).
scale:
  name: paper
  num_envs: 128
  num_steps: 128
  total_steps: 100000000
  obs_norm_steps: 10000
