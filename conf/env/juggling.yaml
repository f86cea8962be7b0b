# env=juggling: the paper's Roboschool Juggling on PyBullet: one paddle, two balls, a table with walls
# tilted towards the paddle; 25 actions (the paddle's 2-D velocity command, 5 values per axis); pixels
# (84x84 gray, stack of 4). Extrinsic reward = bounces on the paddle (evaluation only). Lost balls are
# re-served; an episode ends after 3 lost balls. The paper's settings for this family (32 envs,
# 128-step rollouts, 6 epochs) are in sweeps/juggling.yaml; docs/environments.md lists every choice.
defaults:
  - /schema/env/juggling@_here_
  - _self_
