# agent=extrinsic: plain PPO on the clipped game reward, with dones (the paper's extrinsic-only baseline).
# The curiosity networks still train and their error is still logged, but it is not in the reward.
name: extrinsic
ext_coeff: 1.0
int_coeff: 0.0
use_dones: true
