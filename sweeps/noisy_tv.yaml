# The noisy TV (the paper's noisy-TV figure): the maze of sweeps/maze.yaml with and without a TV whose fifth
# action shows a random picture, for RF and IDF curiosity with the terminal reward (agent=ext_int).
# Run:      python run.py -cd sweeps -cn noisy_tv              (2 feats x TV off/on x 3 seeds = 12 jobs)
# Laptop:   python run.py -cd sweeps -cn noisy_tv scale=laptop env.room_size=3 env.max_episode_steps=1000
#           scale.num_envs=16 scale.num_steps=256 scale.total_steps=245760 agent.num_minibatches=4 seed=0,1
# Preview:  python run.py -cd sweeps -cn noisy_tv dry_run=true
# Feeds the noisy-TV figure (returns.png: mean extrinsic reward vs frames, panels Maze and MazeTV, a line per
#           feature space; tv_presses.png: channel changes per episode): python -m analysis <sweep>
# Settings as sweeps/maze.yaml: 32 envs, 512-step rollouts, 8 epochs, batch-norm features, 20M agent steps.
# Its TV-off cells are the maze sweep's ext_int cells: run after it, they are found finished, not trained
# again, and counted in this sweep too (docs/study-grids.md, "Sweeps share finished cells").
defaults:
  - config
  - override env: maze
  - override agent: ext_int
  - _self_
scale:
  num_envs: 32
  num_steps: 512
  total_steps: 20_000_000
agent:
  update_epochs: 8
  num_minibatches: 8
feat:
  batchnorm: true
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      feat: rf,idf
      env.tv: false,true
      seed: 0,1,2
