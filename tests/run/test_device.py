"""curiosity/run/device.py: which device a run, or a rank of one, computes on."""

from __future__ import annotations

import torch

from curiosity.run.device import resolve_device


def test_each_rank_of_a_machine_takes_its_own_gpu_and_a_named_device_is_taken_as_given():
    assert resolve_device("cuda", 3) == torch.device("cuda", 3)
    assert resolve_device("cuda:1", 3) == torch.device("cuda", 1)
    assert resolve_device("cpu", 3) == torch.device("cpu")
    assert resolve_device("auto", 2) == (torch.device("cuda", 2) if torch.cuda.is_available() else torch.device("cpu"))
