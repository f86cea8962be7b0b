# env=pong2p: two-player Pong, one curious agent on both paddles (36 joint actions), no reward;
# the metric is the episode length (rally length). PettingZoo pong_v3 on multi-agent-ale-py.
defaults:
  - /schema/env/pong2p@_here_
  - _self_
