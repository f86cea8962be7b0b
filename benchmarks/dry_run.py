"""How long a sweep's dry run takes, from `python run.py ... dry_run=true` to its last line.

    python benchmarks/dry_run.py                 # the design card's 192 jobs and paper54 x 2 feats x 3 seeds
    python benchmarks/dry_run.py --hydra         # and Hydra's own per-job path, for the same grids (minutes)
    python benchmarks/dry_run.py --quick         # one 4-job grid, for a quick look
    python benchmarks/dry_run.py --store URI     # against a store that holds runs (MLFLOW_TRACKING_URI)

Each grid runs once untimed (the page cache warm, the bytecode compiled), then `--repeat` times in a
fresh process; the table gives the median wall time, against the targets of curiosity/study/preview.py
on 2 cores: <= 5 s for the 192-job grid, <= 8 s for paper54's 324 jobs. Without --store the dry runs
look into an empty folder's store, which does not exist (a dry run creates nothing).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

GRIDS = {  # name: (command line, jobs, target seconds)
    "design card": (["-m", "feat=rf,idf,vae,pixels", "env=atari48"], 192, 5.0),
    "paper54": (["-cd", str(ROOT / "sweeps"), "-cn", "paper54", "feat=rf,idf", "seed=0,1,2"], 324, 8.0),
}
QUICK = {"4 jobs": (["-m", "feat=rf,idf", "env.game=Pong,Breakout"], 4, 5.0)}
# run.py's Hydra entry point without the preview in front of it: every job launched, composed twice.
HYDRAS_PATH = ("import runpy, curiosity.study.preview as preview; preview.preview = lambda *args: False; "
               f"runpy.run_path({str(ROOT / 'run.py')!r}, run_name='__main__')")  # fmt: skip


def dry_run(args: list[str], cwd: Path, env: dict[str, str], hydras: bool) -> tuple[float, str]:
    """Seconds one dry run of `args` takes in a fresh process, and what it printed."""
    entry = ["-c", HYDRAS_PATH] if hydras else [str(ROOT / "run.py")]
    start = time.perf_counter()
    out = subprocess.run([sys.executable, *entry, *args, "dry_run=true"], cwd=cwd, env=env, capture_output=True,
                         text=True, timeout=1800)  # fmt: skip
    seconds = time.perf_counter() - start
    if out.returncode != 0:
        raise SystemExit(f"the dry run of {' '.join(args)} failed ({out.returncode}):\n{out.stderr[-3000:]}")
    return seconds, out.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="one 4-job grid")
    parser.add_argument("--hydra", action="store_true", help="also time Hydra's own per-job path")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of each grid (the median is shown)")
    parser.add_argument("--store", help="the tracking URI the dry runs look into (default: none there yet)")
    args = parser.parse_args()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true"}
    env.pop("MLFLOW_TRACKING_URI", None)
    if args.store:
        env["MLFLOW_TRACKING_URI"] = args.store
    rows = []
    with tempfile.TemporaryDirectory(prefix="dry-run-") as folder:
        cwd = Path(folder)
        for name, (grid, jobs, target) in (QUICK if args.quick else GRIDS).items():
            _, printed = dry_run(grid, cwd, env, hydras=False)  # warm-up, untimed
            lines = sum(line.startswith("dry-run ") for line in printed.splitlines())
            if lines != jobs:
                raise SystemExit(f"{name}: {lines} dry-run lines, not {jobs}")
            fast = statistics.median(dry_run(grid, cwd, env, hydras=False)[0] for _ in range(args.repeat))
            hydra = f"{dry_run(grid, cwd, env, hydras=True)[0]:.1f}" if args.hydra else "-"
            rows.append(f"| {name} | {jobs} | {fast:.1f} | <= {target:g} | {hydra} |")
    print(f"\ndry runs, median of {args.repeat} (Python {sys.version.split()[0]}, {os.cpu_count()} cores)")
    print("| grid | jobs | seconds | target | Hydra's own path, seconds |\n|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
