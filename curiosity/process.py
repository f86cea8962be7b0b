"""What a process that trains, sweeps or analyses sets up once, first: one explicit call, `configure()`.

Each entry point calls it before anything else: run.py (and so every sweep job and env worker, which
import it), `python -m analysis`, the benchmarks and the tests. Nothing in the package changes the
process on import (tests/test_process.py imports every module in a fresh interpreter and checks), so
what a module does never depends on which module happened to be imported first.

- the allocator (curiosity/malloc.py), before torch's first allocation;
- MLflow's environment: no telemetry, no download progress bars, and no "View run at <URI>" printed
  (credentials and all: the trainer logs the store and the run itself, masked);
- every log record of the process, ours, Hydra's and MLflow's, with credentials masked;
- the `${pid:}` resolver of conf/config.yaml's output directories, and the config schema and the
  `paper_env` group in Hydra's ConfigStore (curiosity/config.py).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from curiosity.malloc import configure_allocator

MALLOC = "system"  # how this process allocates memory: "retain" once configure() kept freed memory for reuse

MLFLOW_ENVIRONMENT = {
    "MLFLOW_DISABLE_TELEMETRY": "true",  # no network here; it costs ~1 s per process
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

    from curiosity.config import register_configs

    # Cached, and Hydra copies the cache into every job's config: a sweep's jobs share their launcher's pid.
    OmegaConf.register_new_resolver("pid", os.getpid, use_cache=True, replace=True)
    register_configs()
    _configured = True
    return MALLOC


def _redacting(factory):
    from curiosity.schema import redact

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
