# env=maze: the paper's 3-D maze on MiniWorld: 9 rooms in a 3x3 grid, start in room 1, a red box in
# room 9 (the furthest room) gives +1 and ends the episode; first-person 84x84 gray, stack of 4.
# env.tv=true adds the noisy TV (a fifth action shows a random picture on a wall of room 1).
# The paper's settings for this family (32 envs, 512-step rollouts, 8 epochs, batch-norm features)
# are in sweeps/maze.yaml and sweeps/noisy_tv.yaml; docs/environments.md lists every choice.
defaults:
  - /schema/env/maze@_here_
  - _self_
