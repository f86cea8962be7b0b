# @package _global_
# env=atari8: the eight Atari games of the paper's Figure 2, one job per game.
# python run.py -m feat=pixels,rf,idf,vae env=atari8
defaults:
  - atari@env
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env.game: BeamRider,Breakout,MontezumaRevenge,Pong,Qbert,Riverraid,Seaquest,SpaceInvaders
