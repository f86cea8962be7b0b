"""curiosity: PPO driven by forward-dynamics curiosity.

Burda et al., 'Large-Scale Study of Curiosity-Driven Learning' (ICLR 2019).
"""

from curiosity.malloc import configure_allocator

# Before anything imports torch: torch reads its huge-page switch once, at its first allocation.
MALLOC = configure_allocator()
