# The 3-D maze, sparse terminal reward (the paper's Unity maze figure): extrinsic only vs extrinsic + curiosity
# (agent=ext_int: 1 x extrinsic + 0.01 x intrinsic) with RF and IDF features.
# Run:      python run.py -cd sweeps -cn maze                  (2 agents x 2 feats x 3 seeds = 12 jobs)
# Laptop:   python run.py -cd sweeps -cn maze scale=laptop env.room_size=3 env.max_episode_steps=1000 feat=rf
#           scale.num_envs=16 scale.num_steps=256 scale.total_steps=245760 agent.num_minibatches=4 seed=0,1
# Preview:  python run.py -cd sweeps -cn maze dry_run=true
# Feeds the maze figure (returns.png: mean extrinsic reward = share of episodes reaching the goal, vs frames;
#           success.png, maze_rooms.png) and the extrinsic vs extrinsic + intrinsic table: python -m analysis <sweep>
# The paper's settings for this family (its appendix): 32 envs, 512-step rollouts, 8 epochs, batch-norm features.
# The paper states no budget: 20M agent steps (= frames; no frame skip) here. The grid crosses agent x feat,
# so extrinsic-only runs twice per seed: its features train (and are logged) but never enter the reward;
# the analysis labels the two extrinsic (feat.kind=rf|idf). The laptop line is a 3 m-room maze (docs/environments.md,
# "3-D maze": what it showed on 2 cores); its scale values override the sweep's, scale=laptop names it.
defaults:
  - config
  - override env: maze
  - _self_
scale:
  num_envs: 32
  num_steps: 512
  total_steps: 20_000_000
agent:
  update_epochs: 8
  num_minibatches: 8   # 4 envs x 512 steps per minibatch
feat:
  batchnorm: true
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent: extrinsic,ext_int
      feat: rf,idf
      seed: 0,1,2
