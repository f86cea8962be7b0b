# @package _global_
# scale=laptop: about 5 minutes on 2 CPU cores, and it shows learning (Breakout, rf: mean return
# of the last 100 episodes 1.2 -> ~2.7; a random agent scores ~1.2). Same algorithm and networks;
# 32 envs instead of 128, 30 updates of 4096 agent steps.
scale:
  name: laptop
  num_envs: 32
  total_steps: 122880
checkpoint_minutes: 1.0
