# env=atari env.game=<Name>: any ALE game by its Gymnasium name (Breakout, MontezumaRevenge, Pong, ...).
# Reference semantics (docs/authors-code.md §5.1): NoFrameskip-v4, no sticky actions, 1-30
# no-ops, frame skip 4 with max over the last two frames, 84x84 gray without crop, stack 4,
# episodes capped at 4500 agent steps, whole games (no life loss, no fire reset).
defaults:
  - /schema/env/atari@_here_
  - _self_
