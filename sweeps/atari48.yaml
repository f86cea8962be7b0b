# The 48-game comparison: RF vs IDF curiosity on the 48 Atari games, with the random-agent baseline.
# Run:      python run.py -cd sweeps -cn atari48               (48 games x {rf, idf, random} x 3 seeds)
# Laptop:   python run.py -cd sweeps -cn atari48 scale=laptop
# Preview:  python run.py -cd sweeps -cn atari48 dry_run=true
# Feeds the all-games figure (RF, IDF and random per game) and the win-rate table (how often each
# feature space beats the random agent, and IDF vs RF head to head).
# agent=random ignores feat (its run_key leaves it out), so each random cell trains once; its
# duplicate under the other feat is reported as 'already finished' or 'busy', not trained again.
defaults:
  - config
  - override env: atari48
  - _self_
hydra:
  sweeper:
    params:
      agent: curiosity,random
      feat: rf,idf
      seed: 0,1,2
