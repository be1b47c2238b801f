"""Train and test a trajectory-prediction model, or predict with one:
``python train.py [task=predict] [overrides]``."""

import hydra
from omegaconf import DictConfig

from ptnet.tasks.train import execute


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    execute(cfg)


if __name__ == "__main__":
    main()
