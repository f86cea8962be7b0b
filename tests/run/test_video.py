"""curiosity/run/video.py: one episode of the policy as an mp4 at the game's speed (the trainer's own
video artifact: tests/run/test_trainer.py::test_video_artifact)."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import torch

from curiosity.algo.agent import Agent
from curiosity.config import FeatConfig
from curiosity.envs.atari import AtariConfig
from curiosity.run.video import record_video


def test_a_video_holds_each_agent_step_doubled_in_size_at_60_hz_over_the_frame_skip(tmp_path):
    torch.manual_seed(0)
    agent = Agent((4, 84, 84), 6, FeatConfig(kind="rf", dim=16), np.full((4, 84, 84), 100.0, np.float32), 50.0)
    path = tmp_path / "video.mp4"
    out = record_video(agent, AtariConfig(game="Pong"), path, max_steps=6, seed=0, device="cpu")
    assert out["steps"] == 6 and out["return"] == 0.0  # Pong scores nothing in 6 steps
    reader = imageio.get_reader(path)
    frames = [frame for frame in reader]
    assert len(frames) == 7  # the reset frame, then one per step
    assert frames[0].shape == (420, 320, 3)  # Atari's 210 x 160 screen, doubled
    assert reader.get_meta_data()["fps"] == 15.0  # 60 Hz / frame skip 4
