"""Build the sample cache and exit: ``python -m ptnet.preprocess data=<option> [...]``
(conf/preprocess.yaml; the pipeline is :mod:`ptnet.tasks.preprocess`)."""

import hydra
from omegaconf import DictConfig

from ptnet.tasks.preprocess import run


@hydra.main(version_base="1.3", config_path="../../conf", config_name="preprocess")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
