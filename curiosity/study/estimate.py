"""What a grid costs before it runs: agent steps to train, and hours on this machine and per GPU.

A dry run prices each job from throughput measured here, in this order:
  1. finished runs of the same settings in the store (same env family, feat, agent, precision, env
     and step counts, epochs, minibatches), on the same kind of hardware (their `hardware` tag) and,
     on CPU, with the same allocator as this process (their `malloc` tag: with `CURIOSITY_MALLOC=retain`
     the optimisation epochs run faster);
  2. else the benchmark runs recorded in benchmarks/results.jsonl (benchmarks/throughput.py and
     gpu_check.sh append them): the newest row of the same family, feat and precision (on CPU, of
     the same allocator if there is one, else saying which it used), its part timings scaled to the
     job's epochs (env, policy and reward time per step stay, optimisation time grows with the
     epochs); the random agent at the row's env-only speed.
Every estimate says which it used. CPU speeds are turned into core-hours with the cores they were
measured on, then into hours on this machine's cores (assuming speed grows with cores, which
parallel jobs sharing the machine make roughly true).
"""

from __future__ import annotations

import functools
import json
import statistics
from dataclasses import asdict, dataclass
from pathlib import Path

from mlflow import MlflowClient

from curiosity import process
from curiosity.config import Config, PolicyKind
from curiosity.run.store import RunState, sqlite_path
from curiosity.schema import (
    AGENT_TAG,
    ALWAYS_LOGGED,
    CORES_TAG,
    ENV_FAMILY_TAG,
    FEAT_TAG,
    HARDWARE_TAG,
    MALLOC_TAG,
    RUN_KEY_TAG,
)

BENCHMARK_DATA = Path(__file__).resolve().parents[2] / "benchmarks" / "results.jsonl"  # benchmarks/results.py writes it
# The params of a run that set its speed (as logged by the trainer: flattened config keys).
SPEED_PARAMS = ("precision", "scale.num_envs", "scale.num_steps", "agent.update_epochs", "agent.num_minibatches")
STORE_RUNS = 5  # newest matching runs read per setting: enough for a median, cheap for a 576-job grid
# Runs and benchmark rows from before the `malloc` tag count as glibc's own heap: they are, but for
# those of the two days the kept heap was the default (docs/measurements.md).
UNTAGGED_MALLOC = "system"


@dataclass(frozen=True)
class Speed:
    sps: float  # agent steps per second of one job
    cores: int  # CPU cores it was measured on (0 for a GPU)
    source: str  # where the figure comes from, for the reader


@dataclass
class JobCost:
    steps: int  # agent steps still to train (0 when finished)
    cpu: Speed | None
    gpu: Speed | None
    ranks: int = 1  # processes the run trains on (docs/distributed.md): each at the measured speed of its share

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> JobCost:
        speed = lambda d: Speed(**d) if d else None  # noqa: E731
        return cls(data["steps"], speed(data["cpu"]), speed(data["gpu"]), data.get("ranks", 1))


def settings(cfg: Config) -> tuple:
    """The settings speed depends on, as strings as MLflow stores params."""
    learning = cfg.agent.policy == PolicyKind.ppo
    values = (cfg.precision.value, cfg.scale.num_envs, cfg.scale.num_steps, cfg.agent.update_epochs,
              cfg.agent.num_minibatches)  # fmt: skip
    return (cfg.env.kind, cfg.feat.kind if learning else "none", cfg.agent.name, *map(str, values))


def job_cost(cfg: Config, uri: str, key: str, state: RunState, ranks: int = 1) -> JobCost:
    """Steps still to train for a job in `state` (new, resumable or finished) on `ranks` processes, and its speeds."""
    steps = cfg.scale.total_steps
    if state == RunState.FINISHED:
        steps = 0
    elif state == RunState.RESUMABLE:
        steps = max(0, steps - done_steps(uri, cfg.tracking.experiment, key))
    speed_key, malloc = settings(cfg), process.MALLOC
    cpu = store_speed(uri, cfg.tracking.experiment, speed_key, False, malloc) or table_speed(speed_key, False, malloc)
    gpu = store_speed(uri, cfg.tracking.experiment, speed_key, gpu=True) or table_speed(speed_key, gpu=True)
    return JobCost(steps, cpu, gpu, ranks)


def done_steps(uri: str, experiment: str, key: str) -> int:
    """Agent steps a resumable run has logged (its checkpoint is at most that far)."""
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    runs = client.search_runs([exp.experiment_id], f"tags.{RUN_KEY_TAG} = '{key}'") if exp else []
    return max((m.step for r in runs for m in client.get_metric_history(r.info.run_id, ALWAYS_LOGGED)), default=0)


@functools.lru_cache(maxsize=256)
def store_speed(uri: str, experiment: str, key: tuple, gpu: bool, malloc: str = "system") -> Speed | None:
    """Median training speed of the newest finished runs of these settings on CPU (with this allocator),
    or on a GPU (where the host's allocator hardly matters)."""
    db = sqlite_path(uri)
    if db is not None and not db.exists():
        return None  # a dry run creates nothing, not even an empty store
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return None
    family, feat, agent, *values = key
    query = (f"attributes.status = 'FINISHED' and tags.{ENV_FAMILY_TAG} = '{family}' and tags.{FEAT_TAG} = '{feat}' "
             f"and tags.{AGENT_TAG} = '{agent}' and tags.{HARDWARE_TAG} {'!=' if gpu else '='} 'cpu'")  # fmt: skip
    found = client.search_runs([exp.experiment_id], query, order_by=["attributes.start_time DESC"], max_results=200)
    same = [r for r in found if tuple(r.data.params.get(p) for p in SPEED_PARAMS) == tuple(values)]
    if not gpu:
        same = [r for r in same if r.data.tags.get(MALLOC_TAG, UNTAGGED_MALLOC) == malloc]
    same = [r for r in same if r.data.tags.get(CORES_TAG) == same[0].data.tags.get(CORES_TAG)][:STORE_RUNS]
    speeds = []
    for run in same:
        # Every update's speed but the first (it includes one-off set-up: workers, allocator warm-up);
        # updates are equally long in steps, so the run's speed is their harmonic mean.
        history = sorted(client.get_metric_history(run.info.run_id, ALWAYS_LOGGED), key=lambda m: m.step)[1:]
        if history:
            speeds.append(statistics.harmonic_mean([m.value for m in history]))
    if not speeds:
        return None
    cores = 0 if gpu else int(same[0].data.tags.get(CORES_TAG) or 0)
    hardware = same[0].data.tags[HARDWARE_TAG]
    what = f"{_count(len(speeds), 'finished run')} of these settings in the store ({hardware}"
    what += f", {_count(cores, 'core')}, malloc {malloc})" if cores else ")"
    return Speed(statistics.median(speeds), cores, what)


def benchmark_rows(path: Path = BENCHMARK_DATA) -> list[dict]:
    """Every row of the benchmark runs recorded in `path` (benchmarks/results.jsonl), in the order they
    were appended, each with its run's date, settings and machine."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            run = json.loads(line)
            if run.get("benchmark", "throughput") != "throughput":
                continue  # benchmarks/distributed.py's: ranks, not a setting's speed
            where = {"when": run["when"], "cores": run["machine"]["cores"], "gpu": run["machine"]["gpu"]}
            setup = run["settings"] | {"malloc": run["settings"]["malloc"] or UNTAGGED_MALLOC}
            rows += [setup | where | row for row in run["rows"]]
    return rows


def family_of(label: str) -> str:
    """The env family of a benchmark row's env label (Breakout, Mario-1-1, Maze, Pong2P, Juggling, Ant)."""
    named = {"Maze": "maze", "Pong2P": "pong2p", "Juggling": "juggling", "Ant": "ant"}
    return named.get(label, "mario" if label.startswith("Mario-") else "atari")


@functools.lru_cache(maxsize=256)
def table_speed(key: tuple, gpu: bool, malloc: str = "system", path: Path = BENCHMARK_DATA) -> Speed | None:
    family, feat, agent, precision, envs, steps, epochs, _ = key
    rows = [r for r in benchmark_rows(path) if (r["device"] != "cpu") == gpu]
    if feat == "none":  # the random agent steps its envs and nothing else
        candidates = [r for r in rows if family_of(r["label"]) == family]
        if not candidates:
            return None
        candidates = [r for r in candidates if r["num_envs"] == int(envs)] or candidates
        row = candidates[-1]
        run = [r["env_only_sps"] for r in candidates if r["when"] == row["when"]]
        note = "the median env-only speed of its rows"
        return Speed(statistics.median(run), 0 if gpu else row["cores"], _describe(row, note))
    same_feat = [r for r in rows if r["feat"] == feat and r["precision"] == precision]
    candidates = [r for r in same_feat if family_of(r["label"]) == family] or same_feat
    if not candidates:
        return None
    if not gpu:  # rows of this process's allocator, where the table has such rows
        candidates = [r for r in candidates if r["malloc"] == malloc] or candidates
    exact = [
        r for r in candidates if (r["num_envs"], r["num_steps"], r["epochs"]) == (int(envs), int(steps), int(epochs))
    ]
    row = (exact or candidates)[-1]
    batch, parts = row["num_envs"] * row["num_steps"], row["parts_s"]
    fixed = sum(parts[k] for k in ("env", "policy", "reward")) / batch
    optimisation = parts["optimisation"] / batch
    scale = int(epochs) / row["epochs"]
    ceiling = 1 / (fixed + optimisation)
    sps = row["e2e_sps"] / ceiling / (fixed + optimisation * scale)
    notes = []
    if family_of(row["label"]) != family:
        notes.append(f"no {family} row: a {row['label']} one")
    if scale != 1:
        notes.append(f"scaled from {row['epochs']} to {epochs} epochs")
    if not gpu and row["malloc"] != malloc:
        notes.append(f"measured with malloc {row['malloc']}, not {malloc}")
    return Speed(sps, 0 if gpu else row["cores"], _describe(row, "; ".join(notes)))


def _describe(row: dict, note: str) -> str:
    where = row["gpu"] if row["device"] != "cpu" else f"{row['cores']} cores"
    text = (f"benchmarks/results.jsonl, {row['when']}: {row['label']}, {row['num_envs']} envs x "
            f"{row['num_steps']} steps, {row['epochs']} epochs, {where}")  # fmt: skip
    return text + (f"; {note}" if note else "")


NO_CPU_SPEED = "estimate: this machine: no throughput measured for these settings (benchmarks/throughput.py)"
NO_GPU_SPEED = "estimate: per GPU: no GPU throughput measured here yet (benchmarks/gpu_check.sh records one)"


def _on_ranks(todo: list[JobCost], kind: str) -> list[str]:
    """Runs on several ranks: each rank steps its share at the measured speed on as many cores (or a GPU)
    as the speed was measured on, so a run's wall time is its share's (data-parallel scaling assumed)."""
    lines = []
    for ranks in sorted({c.ranks for c in todo if c.ranks > 1}):
        runs = [c for c in todo if c.ranks == ranks and (c.cpu if kind == "cpu" else c.gpu) is not None]
        if runs:
            speed = runs[0].cpu if kind == "cpu" else runs[0].gpu
            assert speed is not None
            each = max(c.steps for c in runs) / speed.sps / ranks / 3600
            per = f"{_count(speed.cores, 'core')} each" if kind == "cpu" else "a GPU each"
            lines.append(f"  {_count(len(runs), 'run')} on {ranks} ranks ({per}): about {_hours(each)} h a run")
    return lines


def _count(n: int, word: str) -> str:
    return f"{n} {word}" + "s" * (n != 1)


def _hours(value: float) -> str:
    return f"{value:,.1f}" if value < 100 else f"{value:,.0f}"


def grid_cost(costs: list[JobCost], cores: int, jobs: int | None = None) -> list[str]:
    """What these distinct runs cost (`jobs` cells of a grid may share a run), a line each: agent steps,
    hours on `cores` CPU cores, GPU-hours, each followed by where its speeds come from."""
    todo = [c for c in costs if c.steps]
    shared = f" ({len(costs)} distinct runs)" if jobs not in (None, len(costs)) else ""
    total = sum(c.steps for c in todo)
    count = _count(len(costs) if jobs is None else jobs, "job")
    lines = [
        f"estimate: {count}{shared}, {len(costs) - len(todo)} finished, {len(todo)} to train: {total:,} agent steps"
    ]
    if not todo:
        return lines
    for kind in ("cpu", "gpu"):
        groups: dict[Speed, list[int]] = {}
        unpriced = 0
        for cost in todo:
            speed = cost.cpu if kind == "cpu" else cost.gpu
            if speed is None:
                unpriced += 1
            else:
                groups.setdefault(speed, []).append(cost.steps)
        # CPU speeds count the cores they were measured on; GPU speeds are per GPU.
        hours = sum(sum(steps) / s.sps / 3600 * (s.cores if kind == "cpu" else 1) for s, steps in groups.items())
        if not groups:
            lines.append(NO_CPU_SPEED if kind == "cpu" else NO_GPU_SPEED)
            continue
        if kind == "cpu":
            lines.append(
                f"estimate: this machine: {_hours(hours / cores)} h on its {cores} cores ({_hours(hours)} core-hours)"
            )
        else:
            lines.append(f"estimate: per GPU: {_hours(hours)} GPU-hours")
        for speed, steps in groups.items():
            lines.append(f"  {_count(len(steps), 'run')} at {speed.sps:,.0f} steps/s a job, from {speed.source}")
        lines += _on_ranks(todo, kind)
        if unpriced:
            lines.append(f"  {_count(unpriced, 'run')} not counted: no throughput measured for their settings")
    return lines
