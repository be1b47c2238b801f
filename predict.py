"""Predict with a trained checkpoint: ``python predict.py ckpt_path=<file> [data=...]``
(:func:`ptnet.tasks.predict.run` on ``conf/predict.yaml``)."""

from ptnet.runtime import hydra_entry
from ptnet.tasks.predict import run

if __name__ == "__main__":
    hydra_entry("predict", run)
