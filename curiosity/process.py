"""What a process that trains, sweeps or analyses sets up once, first: one explicit call, `configure()`;
and what it may know of itself: the cores it may use, the code it runs, whether another process is alive.

Each entry point calls it before anything else: run.py (and so every sweep job and env worker, which
import it), `python -m analysis`, the benchmarks and the tests. Nothing in the package changes the
process on import (tests/test_process.py imports every module in a fresh interpreter and checks), so
what a module does never depends on which module happened to be imported first.

- the allocator (curiosity/malloc.py), before torch's first allocation;
- MLflow's environment: no telemetry, no download progress bars, and no "View run at <URI>" printed
  (credentials and all: the trainer logs the store and the run itself, masked);
- every log record of the process, ours, Hydra's and MLflow's, with credentials masked (`redact`);
- the `${pid:}` resolver of conf/config.yaml's output directories.

What composes a config also registers the schema in Hydra's ConfigStore
(curiosity/study/configstore.py), which an analysis or a benchmark never needs.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
from pathlib import Path

from curiosity.malloc import configure_allocator

MALLOC = "system"  # how this process allocates memory: "retain" once configure() kept freed memory for reuse

MLFLOW_ENVIRONMENT = {
    "MLFLOW_DISABLE_TELEMETRY": "true",  # no network here: each process would wait on it
    "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false",  # a bar for every checkpoint and curve download
    "MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT": "true",  # "View run ... at: <tracking URI>", password included
}

_configured = False


def configure() -> str:
    """Set this process up (once; later calls change nothing). Returns MALLOC."""
    global MALLOC, _configured
    if _configured:
        return MALLOC
    MALLOC = configure_allocator()
    for key, value in MLFLOW_ENVIRONMENT.items():
        os.environ.setdefault(key, value)
    logging.setLogRecordFactory(_redacting(logging.getLogRecordFactory()))

    from omegaconf import OmegaConf

    # Cached, and Hydra copies the cache into every job's config: a sweep's jobs share their launcher's pid.
    OmegaConf.register_new_resolver("pid", os.getpid, use_cache=True, replace=True)
    _configured = True
    return MALLOC


def _redacting(factory):
    def make_record(*args, **kwargs) -> logging.LogRecord:
        record = factory(*args, **kwargs)
        message = record.getMessage()
        if record.exc_info:  # the traceback too: an error message may quote the URI
            message += "\n" + logging.Formatter().formatException(record.exc_info)
        masked = redact(message)
        if masked != message:
            record.msg, record.args, record.exc_info, record.exc_text = masked, None, None, None
        return record

    return make_record


# Also as Hydra writes overrides, with ':' escaped: http\://user\:password@host.
_CREDENTIALS = re.compile(
    r"(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*\\?://)(?P<user>[^:/@\s\\]*)(?P<sep>\\?:)(?P<secret>[^@\s]+)@"
)
_SECRET_PARAMS = re.compile(r"(?i)\b(?P<key>password|passwd|pwd|token|secret|api_key)=(?P<secret>[^&\s'\"]+)")


def redact(text: str) -> str:
    """`text` with every URI password (scheme://user:***@host) and password/token query value masked."""
    text = _CREDENTIALS.sub(r"\g<scheme>\g<user>\g<sep>***@", text)
    return _SECRET_PARAMS.sub(r"\g<key>=***", text)


def alive(pid: int) -> bool:
    """Is process `pid` there and not a zombie? A killed trainer whose parent died too stays a zombie
    until something reaps it (on some machines nothing does), and a zombie trains nothing."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # Linux: the state is the field after the command's closing parenthesis
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def available_cores() -> int:
    """Cores this process may use: its affinity, or its SLURM allocation when SLURM does not pin CPUs; a
    rank of several that torchrun started on one machine gets its share of them."""
    cores = len(os.sched_getaffinity(0))
    slurm = os.environ.get("SLURM_CPUS_PER_TASK")
    cores = min(cores, int(slurm)) if slurm and slurm.isdigit() else cores
    if "TORCHELASTIC_RUN_ID" in os.environ:  # torchrun's ranks share the machine (srun's tasks have their own)
        cores //= int(os.environ.get("LOCAL_WORLD_SIZE") or 1)
    return max(1, cores)


def launched_ranks() -> int:
    """How many processes the launcher started for this one run: torchrun's WORLD_SIZE, the tasks of an
    srun step (SLURM_STEP_NUM_TASKS: not a batch script's allocation, which runs one process), else 1."""
    if "WORLD_SIZE" in os.environ:
        return int(os.environ["WORLD_SIZE"])
    return int(os.environ.get("SLURM_STEP_NUM_TASKS") or 1) if "SLURM_PROCID" in os.environ else 1


def launched_rank() -> int:
    """This process' rank among them (0 when it is the only one)."""
    if launched_ranks() == 1:
        return 0
    return int(os.environ.get("RANK") or os.environ.get("SLURM_PROCID") or 0)


def git_sha() -> str:
    """The commit of the code this process runs, `-dirty` when tracked files changed, or "unknown"."""
    root = Path(__file__).resolve().parent.parent

    def git(*args):
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() if out.returncode == 0 else ""

    try:
        sha = git("rev-parse", "--verify", "-q", "HEAD")
        if sha and git("status", "--porcelain", "--untracked-files=no"):
            sha += "-dirty"
        return sha or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
