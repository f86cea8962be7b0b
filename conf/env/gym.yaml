# env=gym env.id=<id>: any registered Gymnasium env with image observations (or rgb_array rendering)
# and discrete actions (or env.action_bins=<n> for continuous ones), as 84x84 gray, stack of 4.
# Examples: env.id=MiniWorld-FourRooms-v0, env.id=ALE/Pong-v5, env.id=curiosity/MazeTV-v0;
# env.id=<module>:<id> imports <module> first (how a package outside this project registers its ids).
defaults:
  - /schema/env/gym@_here_
  - _self_
