"""curiosity/envs/vector.py: same-step reset, raw returns, worker errors, light workers (docs/authors-code.md §2.2)."""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest

from curiosity.envs.vector import VecEnv
from tests.conftest import ROOT
from tests.fake_env import BrokenEnv, CountingEnv


@pytest.mark.parametrize("workers", [0, 2])
def test_vec_env_same_step_autoreset_and_raw_returns(workers):
    # Each env: reward t at frame t, episode of 3 frames -> return 1+2+3 = 6 (unclipped).
    make = functools.partial(CountingEnv, episode_frames=3)  # picklable: workers are spawned
    with VecEnv(make, seeds=[1, 2, 3], num_workers=workers) as venv:
        obs = venv.reset()
        assert obs.shape == (3, 210, 160, 3) and (obs == 0).all()
        for step in range(1, 7):
            obs, rewards, dones, episodes = venv.step(np.array([1, 2, 0]))
            expected_t = step % 3  # after the 3rd step the env is reset in the same step
            assert (obs == expected_t).all()
            assert rewards.tolist() == [float((step - 1) % 3 + 1)] * 3
            assert dones.tolist() == [step % 3 == 0] * 3
            if step % 3 == 0:
                assert sorted(ep["env"] for ep in episodes) == [0, 1, 2]
                assert all(ep["return"] == 6.0 and ep["length"] == 3 for ep in episodes)
            else:
                assert episodes == []


def test_vec_env_never_steps_an_env_without_an_action():
    venv = VecEnv(lambda: CountingEnv(episode_frames=2), seeds=[0], num_workers=0)
    venv.reset()
    for _ in range(5):
        venv.step(np.array([2]))
    env = venv._group.envs[0]
    assert env.actions == [2] * 5  # every transition is a real action: no NEXT_STEP no-op reset steps
    assert env.resets == 3  # the first reset plus one per finished episode
    venv.close()


def test_vec_env_reports_worker_errors():
    with VecEnv(BrokenEnv, seeds=[0, 1], num_workers=2) as venv:
        venv.reset()
        with pytest.raises(RuntimeError, match="boom"):
            venv.step(np.array([0, 0]))


def test_env_workers_stay_light():
    """Spawn runs the parent's main module again in every env worker, as `__mp_main__`; for run.py
    that must not load the trainer's heavy libraries (each worker would hold them all)."""
    heavy = ("torch", "mlflow", "pandas", "pyarrow")
    probe = (
        "import runpy, sys; runpy.run_path('run.py', run_name='__mp_main__'); "
        f"print([m for m in {heavy!r} if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
