"""Entry points: one module per command, each a ``run(cfg)`` on its ``conf/<name>.yaml``
(``python -m ptnet.tasks.<name>``; ``train.py``, ``predict.py`` and ``sweep.py`` at the root)."""
