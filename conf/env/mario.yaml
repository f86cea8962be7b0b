# env=mario env.level=<world>-<stage>: Super Mario Bros (gym-super-mario-bros + nes-py; the ROM ships).
# Reference semantics (docs/authors-code.md §5.2): 14 button combinations, frame skip 4
# keeping the last frame, 84x84 gray cropped, stack 4, episodes until game over (all lives,
# through the following levels), extrinsic reward = x-progress (evaluation only).
defaults:
  - /schema/env/mario@_here_
  - _self_
