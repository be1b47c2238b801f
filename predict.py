"""Predict with a trained checkpoint: ``python predict.py ckpt_path=<file> [data=...]``."""

import hydra
from omegaconf import DictConfig

from ptnet.tasks.predict import predict


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    predict(cfg)


if __name__ == "__main__":
    main()
