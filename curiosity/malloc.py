"""How this process allocates memory: huge pages, and (opt-in) freed memory kept for the next minibatch.

An update allocates and frees hundreds of 25-250 MB activations. Two process-wide choices, made by
`curiosity.process.configure()` (before torch loads):

Huge pages. PyTorch's CPU allocator backs tensors of 2 MB and more with transparent huge pages when
THP_MEM_ALLOC_ENABLE is set (pytorch/pytorch#93888), rather than faulting each in 4 KB at a time
(turning one minibatch's uint8 stacks into float: 48 ms -> 21 ms). A user's own
THP_MEM_ALLOC_ENABLE=0 is left alone.

Freed memory kept (glibc), with CURIOSITY_MALLOC=retain. glibc gives every allocation above 32 MB its
own mmap and unmaps it on free. A minibatch at 128 envs allocates and frees about 1 GB of such blocks
(the normalised batch, each convolution's output and gradient), so the kernel faults in and zeroes
every one of them again, in kernel time. With `retain`, large blocks come from the heap instead, and
the heap is never trimmed, so the next minibatch reuses the memory the last one freed: the
optimisation epochs run faster. The price is the heap's high-water mark, fragmentation included: a
higher peak RSS (both measured on two CPUs: docs/measurements.md). On a cluster a job
sized by what earlier runs used would be killed for that, so glibc's own behaviour is the default
(`system`) and the speed is opt-in.

Setting one of the glibc tunables `retain` would set yourself (`MALLOC_MMAP_MAX_`,
`glibc.malloc.mmap_max` in `GLIBC_TUNABLES`, and so on for the others in `USERS_OWN`) wins over it.
Elsewhere than glibc `retain` does nothing.
"""

from __future__ import annotations

import ctypes
import os
import platform

ENV = "CURIOSITY_MALLOC"
CHOICES = ("system", "retain")
M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # glibc's malloc.h
NEVER_TRIM = 2**31 - 1  # mallopt takes an int: the heap's top is returned only past 2 GB free
USERS_OWN = ("mmap_max", "mmap_threshold", "trim_threshold", "top_pad")  # glibc's names for these settings


def users_own_tunables() -> bool:
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    return any(f"MALLOC_{name.upper()}_" in os.environ or f"glibc.malloc.{name}" in tunables for name in USERS_OWN)


def configure_allocator() -> str:
    """Huge pages unless the user said otherwise; then `CURIOSITY_MALLOC` (default `system`); returns the latter."""
    os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
    choice = os.environ.get(ENV, "system")
    if choice not in CHOICES:
        raise ValueError(f"{ENV}={choice!r} is not one of {', '.join(CHOICES)}")
    if choice == "system" or platform.libc_ver()[0] != "glibc" or users_own_tunables():
        return "system"
    libc = ctypes.CDLL(None)
    # The trim threshold first: with mmap off but the heap still trimmed, freed blocks would go back anyway.
    if not libc.mallopt(M_TRIM_THRESHOLD, NEVER_TRIM) or not libc.mallopt(M_MMAP_MAX, 0):
        return "system"
    return "retain"
