# @package _global_
# env=atari_sparse5: the five sparse-reward games of the paper's extrinsic vs extrinsic + intrinsic
# table, one job per game: python run.py -m agent=extrinsic,ext_int env=atari_sparse5
defaults:
  - atari@env
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env.game: Gravitar,Freeway,Venture,PrivateEye,MontezumaRevenge
