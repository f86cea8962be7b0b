#!/usr/bin/env bash
# The GPU check, ready to run on any one-GPU node (under 8 minutes with 16 cores):
#   bash benchmarks/gpu_check.sh            # GPU against CPU numerics, then the throughput table
#   bash benchmarks/gpu_check.sh --quick    # CPU only, tiny settings: what CI runs so it never rots
# With 2 GPUs or more it then measures one run on 1 and 2 ranks over NCCL (benchmarks/distributed.py).
# Installs what it needs first (install.sh: safe to re-run; on a GPU node put a CUDA torch in .venv
# first, or let pip's default Linux wheel, which is a CUDA one, come in). Writes one results file,
# benchmarks/gpu_check-<date>.md or GPU_CHECK_OUT; exits non-zero when a check fails.
set -euo pipefail
cd "$(dirname "$0")/.."
bash install.sh > /dev/null
out=${GPU_CHECK_OUT:-benchmarks/gpu_check-$(date +%Y%m%d-%H%M).md}
.venv/bin/python benchmarks/gpu_check.py --out "$out" "$@"
gpus=$(nvidia-smi -L 2>/dev/null | wc -l || true)
if [[ " $* " != *" --quick "* ]] && [ "${gpus:-0}" -ge 2 ]; then
  .venv/bin/python benchmarks/distributed.py --device cuda --ranks 1,2 --num-envs 128 --note "NCCL, 2 GPUs" | tee -a "$out"
fi
