# agent=random: uniform random actions, same wrappers and budget, logged like any run; nothing is
# trained. The reference of the win-rate tables: python run.py -m agent=random env=atari48
# Its run_key ignores feat and the PPO settings, so crossing it with feat=rf,idf trains it once.
name: random
policy: random
