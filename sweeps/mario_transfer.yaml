# Mario generalisation, step 2 of 2: on levels 1-2 and 1-3, fine-tune the 1-1 runs of mario_pretrain
# (init_from=env.level:1-1: the finished run of the same config on level 1-1) against training
# from scratch (init_from=null). Run mario_pretrain first, at the same scale.
# Run:      python run.py -cd sweeps -cn mario_transfer              (2 levels x 2 feats x 2 starts x 3 seeds = 24 jobs)
# Laptop:   python run.py -cd sweeps -cn mario_transfer scale=laptop
# Preview:  python run.py -cd sweeps -cn mario_transfer dry_run=true
# Feeds the generalisation figure (extrinsic return on 1-2 and 1-3: rf and idf, from scratch and from 1-1):
#           python -m analysis <mario_transfer sweep> --out mario_transfer/
defaults:
  - mario_pretrain
  - _self_
hydra:
  sweeper:
    params:
      env.level: 1-2,1-3
      init_from: null,env.level:1-1
