# Mario with large batch: RF curiosity with 128 vs 2048 parallel envs, against gradient updates.
# Run:      python run.py -cd sweeps -cn mario_scaling               (2 env counts x 3 seeds = 6 jobs)
#           2048 envs: 16 ranks of 128 each, as the authors ran it (SLURM: hydra.launcher.nodes=2
#           hydra.launcher.tasks_per_node=8, docs/clusters.md), or one machine with ~60 GB and many cores.
# Laptop:   python run.py -cd sweeps -cn mario_scaling scale=laptop scale.num_envs=8,32  (counts that fit 2 cores)
# Preview:  python run.py -cd sweeps -cn mario_scaling dry_run=true
# Feeds the large-batch figure (returns and best returns vs gradient updates, one line per env count):
#           python -m analysis <mario_scaling sweep> --out mario_scaling/
defaults:
  - config
  - override env: mario
  - _self_
feat:
  kind: rf
agent:
  update_epochs: 6
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      scale.num_envs: 128,2048
      seed: 0,1,2
