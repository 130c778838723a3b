"""Train PPO: ``python -m train.ppo ...`` is ``python -m train.run --algo ppo ...`` (see :mod:`train.run`)."""

from __future__ import annotations

import functools
import sys

from . import run
from .cli import cli
from .run import find_resume_point, train

__all__ = ["build_parser", "cli", "find_resume_point", "main", "train"]

build_parser = functools.partial(run.build_parser, "ppo")
main = functools.partial(run.main, algo="ppo")

if __name__ == "__main__":
    sys.exit(cli(main))
