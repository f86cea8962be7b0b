"""Entry point: python run.py [env=atari env.game=<Game>] [feat=rf|idf|vae|pixels] [agent=...] [scale=...].

Hydra composes conf/config.yaml with the command-line overrides (with -m, or an env set such as
env=atari48, one job per cell of the grid); curiosity.study.validation checks each job's config before
anything trains; curiosity.run.trainer.train runs it and records it in MLflow. A sweep's dry run goes
to curiosity.study.preview first, which prints it without launching its jobs.
"""

import logging
import os
import signal
import sys
import traceback
from pathlib import Path

import hydra
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from curiosity import process
from curiosity.process import available_cores, launched_rank
from curiosity.study.configstore import register_configs
from curiosity.study.cores import is_multirun, share_machine
from curiosity.study.validation import validate

# The process set-up (curiosity/process.py), before torch loads, and the config schema in Hydra's
# ConfigStore: here, at the top, for the run itself, each submitit and Ray worker (which then composes
# its job's config from the ConfigStore) and each spawned env worker, which import this module; and
# again at the top of main() for joblib's workers, which receive main() pickled by value and never
# import this module.
try:
    process.configure()
except ValueError as err:  # CURIOSITY_MALLOC names no allocator mode
    print(err, file=sys.stderr)
    sys.exit(2)  # bad input (curiosity/run/errors.py: EXIT_BAD_INPUT), before anything runs
register_configs()

# The env workers are spawned processes, and spawn imports this module again in each of them: so
# MLflow (with pandas and pyarrow) and torch load inside the functions below, never at the top, and a
# worker holds its envs and little else (tests/envs/test_vector.py: test_env_workers_stay_light).

log = logging.getLogger("curiosity")


CONFIG_PATH, CONFIG_NAME = "conf", "config"


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name=CONFIG_NAME)
def main(cfg: DictConfig) -> str:
    process.configure()  # once per process: a no-op where the import above already did it
    register_configs()
    from curiosity.study.isolation import in_child, isolated
    from curiosity.study.sweep import scrub_hydra_files, stop_with_the_launcher

    scrub_hydra_files()
    with stop_with_the_launcher():
        return in_child(run_job, cfg) if isolated(cfg) else run_job(cfg)  # a local sweep's job: in_child says why


def run_job(cfg: DictConfig) -> str:
    from curiosity.study.sweep import dry_run, parent_run_id, record_outcome

    typed, cost = None, None
    try:
        typed = share_machine(validate(cfg), available_cores())
        if typed.dry_run:
            status, cost = dry_run(typed)
        else:
            from curiosity.run.trainer import train  # torch loads only once the config is known to be good

            status = train(typed, parent_run_id())
    except BaseException as err:
        return stopped(err, typed)
    if is_multirun() and launched_rank() == 0:  # a job of several srun tasks is one run, recorded once
        record_outcome(status, typed, cost=cost)
    return status


def stopped(err: BaseException, typed) -> str:
    """One line saying why, and the exit status (single run) or the outcome (multirun job) that goes with it.

    Each expected stop's outcome and exit status: curiosity/run/errors.py, STOPS."""
    from curiosity.run.errors import Outcome, Preempted, how_it_stops
    from curiosity.study.sweep import record_outcome

    stop = how_it_stops(err)
    if stop is None and not isinstance(err, Exception):
        raise err  # SystemExit and the like: not ours to report
    if not is_multirun():
        if stop is None:
            raise err  # a bug: the traceback is the report
        log.error("%s", message(err))
        sys.exit(stop.exit_code)
    # One failed cell must not stop the sweep; the sweep's summary lists it at the end.
    if stop is not None:
        log.error("job %s: %s", stop.outcome, message(err))
    else:
        log.exception("job failed")
    outcome = stop.outcome if stop is not None else Outcome.FAILED
    if launched_rank() == 0:
        record_outcome(outcome, typed, err)
    if isinstance(err, KeyboardInterrupt):
        raise err  # Ctrl-C stops the whole sweep
    if isinstance(err, Preempted) and err.requeue is not None:
        log.info("checkpoint saved; submitit requeues the job, which resumes the run")
        requeue(err.requeue)
    return outcome


def requeue(handler) -> None:
    """submitit's handler: `scontrol requeue`, then exit. SLURM stops a requeued job's processes with
    SIGTERM, and that can reach the `scontrol` still waiting for its answer: then the requeue was taken,
    and the job exits as submitit's handler would have."""
    import subprocess

    try:
        handler(signal.SIGUSR2, None)  # requeues the SLURM job, then exits
    except subprocess.CalledProcessError as failed:
        if failed.returncode != -signal.SIGTERM:
            raise
        log.info("SLURM took the job back for its requeue (it stopped `scontrol requeue` on the way)")
        sys.exit(-1)


def message(err: BaseException) -> str:
    """The last line: a signal's stop as its run's tag says it, anything else as raised."""
    from curiosity.run.errors import Preempted, stop_reason

    return stop_reason(err) if isinstance(err, Preempted | KeyboardInterrupt) else str(err) or type(err).__name__


def composition_error(err: BaseException | None) -> bool:
    """Whether Hydra could not compose the command line or a config file: bad input, not a bug."""
    from hydra.errors import ConfigCompositionException, OverrideParseException, SearchPathException

    return isinstance(err, ConfigCompositionException | OverrideParseException | SearchPathException)


def bad_composition() -> None:
    from curiosity.run.errors import EXIT_BAD_INPUT

    print("bad input: the command line does not compose (above); nothing was started", file=sys.stderr)
    sys.exit(EXIT_BAD_INPUT)


def preview_sweep() -> bool:
    """A sweep's dry run in seconds rather than Hydra's per-job compositions (curiosity/study/preview.py).

    Only a command line that names dry_run may be one (its composed config decides); any other starts
    no preview and loads none of it."""
    if not any("dry_run" in arg for arg in sys.argv[1:]):
        return False
    from curiosity.study.preview import preview

    return preview(sys.argv[1:], Path(__file__).resolve(), CONFIG_PATH, CONFIG_NAME)


if __name__ == "__main__":
    if preview_sweep():
        sys.exit(0)
    # An unknown option (feat=nope), a value of the wrong type (feat.dim=abc), a sweep file that does not
    # exist: Hydra says which, and the valid choices, then exits 1; the status is the bad-input one.
    try:
        main()
    except SystemExit as stop:
        if stop.code != 1 or not composition_error(stop.__context__):  # Hydra exits inside its `except`
            raise
        bad_composition()
    except Exception as err:
        # Hydra raises it instead with HYDRA_FULL_ERROR=1, or when a tracer (a debugger, coverage) is on.
        if not composition_error(err):
            raise
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            traceback.print_exc()
        else:  # in Hydra's own words
            print(err, *([err.__cause__] if isinstance(err.__cause__, OmegaConfBaseException) else []), sep="\n",
                  file=sys.stderr)  # fmt: skip
        bad_composition()
