"""What one update computes: features, forward dynamics, the curiosity reward, the policy and PPO's update.

Imports only the config and the environments' interfaces, never `curiosity.run` or `curiosity.study`:
the algorithm does not know it is being tracked, checkpointed or swept.
"""
