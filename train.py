"""Train and test a trajectory-prediction model: ``python train.py [overrides]``
(:func:`ptnet.tasks.train.run` on ``conf/train.yaml``)."""

from ptnet.runtime import hydra_entry
from ptnet.tasks.train import run

if __name__ == "__main__":
    hydra_entry("train", run)
