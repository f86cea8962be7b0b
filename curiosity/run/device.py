"""Where a run computes, and in which precision: its device, TF32, and whether bf16 would be slow here."""

from __future__ import annotations

import torch

from curiosity.config import Precision


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """auto: the GPU where there is one, else the CPU. Rank i of a machine's ranks takes its GPU i
    (cuda: or auto); cuda:<n> is taken as given (config validation has checked that it exists)."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device("cuda", local_rank) if name == "cuda" else torch.device(name)


def set_tf32(allowed: bool) -> None:
    """TF32 (10-bit mantissa) inside fp32 convolutions and matmuls on Ampere+ GPUs. PyTorch allows it
    for cuDNN convolutions by default; the reference ran in true fp32, so we turn it off unless asked."""
    mode = "tf32" if allowed else "ieee"
    conv = getattr(torch.backends.cudnn, "conv", None)
    if conv is not None and hasattr(conv, "fp32_precision"):  # torch >= 2.9
        conv.fp32_precision = mode
        torch.backends.cuda.matmul.fp32_precision = mode
    else:
        torch.backends.cudnn.allow_tf32 = allowed
        torch.backends.cuda.matmul.allow_tf32 = allowed


def slow_bf16(precision: Precision, device: torch.device) -> str | None:
    """Why precision=bf16 would be slow here, or None. oneDNN has bf16 kernels for AVX-512 and AMX CPUs
    only; elsewhere (AVX2) bf16 convolutions take a fallback path (measured: docs/measurements.md)."""
    if precision != Precision.bf16 or device.type != "cpu" or torch.ops.mkldnn._is_mkldnn_bf16_supported():
        return None
    isa = torch.backends.cpu.get_cpu_capability()
    return (
        f"precision=bf16 on a CPU without bf16 kernels in oneDNN ({isa}; they need AVX-512, best with AMX): "
        "bf16 convolutions take a slow fallback path (the policy's forward and backward 18x slower than in fp32 "
        "on an AVX2 EPYC). Training goes on as asked; precision=fp32 is faster on this machine"
    )
