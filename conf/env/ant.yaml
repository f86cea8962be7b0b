# env=ant: the paper's Roboschool Ant on PyBullet (AntBulletEnv-v0), from pixels: a follow camera at
# 84x84 gray, stack of 4; 8 joints, each a categorical head over 5 torque values. Distance along the
# track, displacement and episode length are for evaluation only. The paper's settings for this family
# (32 envs, 128-step rollouts, 6 epochs) are in sweeps/ant.yaml; docs/environments.md lists every choice.
defaults:
  - /schema/env/ant@_here_
  - _self_
