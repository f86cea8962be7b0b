# agent=curiosity (default): pure curiosity. The game reward is never seen; dones are ignored.
name: curiosity
ext_coeff: 0.0
int_coeff: 1.0
use_dones: false
