"""Freed memory stays in the process (glibc), so an update's activations stop page-faulting afresh.

glibc gives every allocation above 32 MB its own mmap and unmaps it on free. An update allocates and
frees about 1 GB of such blocks per minibatch at 128 envs (the normalised batch, each convolution's
output and gradient), so the kernel faults in and zeroes every one of them again: with rf in fp32,
about a quarter of `learn`'s time went to the kernel. Here large blocks come from the heap instead,
and the heap is never trimmed, so the next minibatch reuses the memory the last one freed (the
optimisation epochs 1.14-1.40x faster, benchmarks/RESULTS.md). The price is the heap's high-water
mark, fragmentation included: peak RSS 5-26 % higher there; it settles after the first update.

`CURIOSITY_MALLOC=system` keeps glibc's own behaviour; so does setting one of these glibc tunables
yourself (`MALLOC_MMAP_MAX_`, `glibc.malloc.mmap_max` in `GLIBC_TUNABLES`, and so on for the others in
`USERS_OWN`). Elsewhere than glibc this does nothing.
"""

from __future__ import annotations

import ctypes
import os
import platform

ENV = "CURIOSITY_MALLOC"
CHOICES = ("retain", "system")
M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # glibc's malloc.h
NEVER_TRIM = 2**31 - 1  # mallopt takes an int: the heap's top is returned only past 2 GB free
USERS_OWN = ("mmap_max", "mmap_threshold", "trim_threshold", "top_pad")  # glibc's names for these settings


def users_own_tunables() -> bool:
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    return any(f"MALLOC_{name.upper()}_" in os.environ or f"glibc.malloc.{name}" in tunables for name in USERS_OWN)


def configure_malloc() -> str:
    """Apply `CURIOSITY_MALLOC` (default `retain`) to this process; returns what is in force."""
    choice = os.environ.get(ENV, "retain")
    if choice not in CHOICES:
        raise ValueError(f"{ENV}={choice!r} is not one of {', '.join(CHOICES)}")
    if choice == "system" or platform.libc_ver()[0] != "glibc" or users_own_tunables():
        return "system"
    libc = ctypes.CDLL(None)
    if not (libc.mallopt(M_MMAP_MAX, 0) and libc.mallopt(M_TRIM_THRESHOLD, NEVER_TRIM)):
        return "system"
    return "retain"
