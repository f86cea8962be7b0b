"""curiosity: PPO driven by forward-dynamics curiosity.

Burda et al., 'Large-Scale Study of Curiosity-Driven Learning' (ICLR 2019).
"""

import os

# PyTorch's CPU allocator backs tensors of 2 MB and more with transparent huge pages when this is set
# (pytorch/pytorch#93888). An update allocates and frees hundreds of 50-250 MB activations; with 4 KB
# pages each one page-faults afresh (turning one minibatch's uint8 stacks into float: 48 ms -> 21 ms).
# torch reads the variable once, at its first allocation, so it is set before anything imports torch;
# setdefault leaves a user's own choice (THP_MEM_ALLOC_ENABLE=0) alone.
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

from curiosity.malloc import configure_malloc  # noqa: E402  (after the variable above, before torch)

MALLOC = configure_malloc()
