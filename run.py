"""Entry point: python run.py [env=atari env.game=<Game>] [feat=rf|idf|vae|pixels] [agent=...] [scale=...].

Hydra composes conf/config.yaml with the command-line overrides; curiosity.config checks the result
before anything trains; curiosity.trainer.train runs it and records it in MLflow.
"""

import logging
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from curiosity.config import ConfigError, validate
from curiosity.tracking import RunInProgress

log = logging.getLogger("curiosity")


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> str:
    try:
        typed = validate(cfg)
        from curiosity.trainer import train  # torch loads only once the config is known to be good

        return train(typed)
    except (ConfigError, RunInProgress) as err:
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            raise  # the job fails, the sweep goes on
        log.error("%s", err)
        sys.exit(2)


if __name__ == "__main__":
    main()
