"""curiosity/run/state.py: a run's random streams, saved and restored, go on as if never stopped. (The
state itself is built fresh and restored from checkpoints by every run of tests/run/test_trainer.py.)"""

from __future__ import annotations

import random

import torch

from curiosity.run.state import restore_rng, rng_state, seed_everything


def draws(rng) -> tuple:
    return random.random(), torch.rand(3).tolist(), rng.random(3).tolist()


def test_restored_random_streams_draw_what_the_uninterrupted_ones_draw():
    rng = seed_everything(7)
    draws(rng)
    saved = rng_state(rng)
    uninterrupted = draws(rng)
    other = seed_everything(8)  # another run in this process in between
    draws(other)
    restore_rng(saved, other)
    assert draws(other) == uninterrupted
    assert draws(seed_everything(7)) == draws(seed_everything(7)) != draws(seed_everything(8))
