"""Entry point: python run.py [env=atari env.game=<Game>] [feat=rf|idf|vae|pixels] [agent=...] [scale=...].

Hydra composes conf/config.yaml with the command-line overrides (with -m, or an env set such as
env=atari48, one job per cell of the grid); curiosity.config checks each job's config before
anything trains; curiosity.trainer.train runs it and records it in MLflow.
"""

import logging
import sys

import hydra
from omegaconf import DictConfig

from curiosity.config import ConfigError, validate
from curiosity.sweep import available_cores, dry_run, is_multirun, parent_run_id, record_outcome, share_machine
from curiosity.tracking import RunInProgress

log = logging.getLogger("curiosity")


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> str:
    typed = None
    try:
        typed = share_machine(validate(cfg), available_cores())
        if typed.dry_run:
            status = dry_run(typed)
        else:
            from curiosity.trainer import train  # torch loads only once the config is known to be good

            status = train(typed, parent_run_id())
    except (ConfigError, RunInProgress) as err:
        if not is_multirun():
            log.error("%s", err)
            sys.exit(2)
        log.error("job failed: %s", err)
        record_outcome("busy" if isinstance(err, RunInProgress) else "failed", typed, err)
        return "failed"
    except Exception as err:
        if not is_multirun():
            raise
        # One failed cell must not stop the sweep; the sweep's summary lists it at the end.
        log.exception("job failed")
        record_outcome("failed", typed, err)
        return "failed"
    if is_multirun():
        record_outcome(status, typed)
    return status


if __name__ == "__main__":
    main()
