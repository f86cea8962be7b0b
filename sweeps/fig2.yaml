# Figure 2: pure curiosity on the eight Atari games with four feature spaces (pixels, RF, IDF, VAE).
# Run:      python run.py -cd sweeps -cn fig2                  (8 games x 4 feats x 3 seeds = 96 jobs)
# Laptop:   python run.py -cd sweeps -cn fig2 scale=laptop     (same grid, ~8 min a job on 2 cores)
# Preview:  python run.py -cd sweeps -cn fig2 dry_run=true
# Feeds the learning-curve figure (mean extrinsic return vs frames, standard-error bands, one panel
# per game). Super Mario Bros, the figure's ninth panel, joins when the Mario env lands.
defaults:
  - config
  - override env: atari8
  - _self_
hydra:
  sweeper:
    params:
      feat: pixels,rf,idf,vae
      seed: 0,1,2
