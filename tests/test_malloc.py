"""The process's allocator choices (curiosity/malloc.py), checked in a fresh interpreter."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import ROOT

# A 200 MB tensor: how much of it glibc mapped on its own (mallinfo2's hblkhd), and how much of it
# stays resident once freed (ready for the next minibatch's same-sized block).
PROBE = """
import ctypes, json, os
from curiosity import process
process.configure()
import torch

class Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                                      "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = Mallinfo2
rss = lambda: int(open("/proc/self/statm").read().split()[1]) * 4096
mapped, resident = libc.mallinfo2().hblkhd, rss()
x = torch.ones(50_000_000)
mapped = libc.mallinfo2().hblkhd - mapped
del x
print(json.dumps({"malloc": process.MALLOC, "mapped": mapped, "kept": rss() - resident,
                  "huge_pages": os.environ["THP_MEM_ALLOC_ENABLE"]}))
"""
BLOCK = 200_000_000

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="glibc's allocator")


def probe(**env: str) -> dict:
    ours = ("GLIBC_TUNABLES", "THP_MEM_ALLOC_ENABLE", "CURIOSITY_MALLOC")  # this process may carry its own
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k not in ours}
    out = subprocess.run([sys.executable, "-c", PROBE], env=clean | env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_by_default_glibc_maps_a_large_block_and_unmaps_it_when_freed():
    got = probe()
    assert got["malloc"] == "system"
    assert got["mapped"] >= BLOCK, got
    assert got["kept"] < 0.1 * BLOCK, got
    assert got["huge_pages"] == "1"


def test_retain_takes_a_large_block_from_the_heap_and_keeps_it_for_reuse():
    got = probe(CURIOSITY_MALLOC="retain")
    assert got["malloc"] == "retain"
    assert got["mapped"] == 0, got
    assert got["kept"] > 0.9 * BLOCK, got


def test_a_users_own_huge_page_choice_is_left_alone():
    assert probe(THP_MEM_ALLOC_ENABLE="0")["huge_pages"] == "0"


@pytest.mark.parametrize("env", [{"MALLOC_MMAP_THRESHOLD_": "33554432"},
                                 {"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=1000000"}])  # fmt: skip
def test_the_users_own_tunables_win_over_retain(env):
    got = probe(CURIOSITY_MALLOC="retain", **env)
    assert got["malloc"] == "system"
    assert got["mapped"] >= BLOCK, got
    assert got["kept"] < 0.1 * BLOCK, got


def test_a_bad_choice_names_the_valid_ones_in_one_line_before_anything_runs():
    env = {**os.environ, "CURIOSITY_MALLOC": "jemalloc"}
    out = subprocess.run([sys.executable, "run.py", "--cfg", "job"], cwd=ROOT, env=env, capture_output=True, text=True)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip() == "CURIOSITY_MALLOC='jemalloc' is not one of system, retain", out.stderr
    assert not out.stdout
