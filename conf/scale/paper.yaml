# @package _global_
# scale=paper (default): the paper's Atari setting, the ScaleConfig defaults (curiosity/config.py):
# 128 envs x 128 steps, 1e8 agent steps (4e8 frames).
scale:
  name: paper
