# agent=curiosity (default): pure curiosity, the AgentConfig defaults (curiosity/config.py): the game
# reward is never seen (ext_coeff 0, int_coeff 1) and dones are ignored (use_dones false).
name: curiosity
