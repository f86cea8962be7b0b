# env=juggling: the paper's Roboschool Juggling on PyBullet: one paddle, two balls, a table with walls
# tilted towards the paddle; 25 actions (the paddle's 2-D velocity command, 5 values per axis); pixels
# (84x84 gray, stack of 4). Extrinsic reward = bounces on the paddle (evaluation only). Lost balls are
# re-served; an episode ends after 3 lost balls. The paper's settings for this family (32 envs,
# 128-step rollouts, 6 epochs) are in sweeps/juggling.yaml; the README's "Juggling and Ant" lists every choice.
defaults:
  - /schema/env/juggling@_here_
  - _self_

action_bins: 5
tilt_degrees: 3.0
substeps: 8
max_lost: 3
max_episode_steps: 10000
