"""Run a sweep and write its report:
``python sweep.py <name> [--quick] [--report-only] [overrides]``."""

import sys

from ptnet.tasks.sweep import main

if __name__ == "__main__":
    sys.exit(main())
