"""Command-line pieces shared by the train scripts: exit status, the disturbance-bound and
per-algorithm flags."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from safe_joints.core.errors import ParameterError, SafeJointsError

from .algos import ALGOS
from .config import parse_assignments

__all__ = ["add_algo_kwargs", "add_wbar_fraction", "algo_kwargs", "cli", "yaml_mapping"]


def cli(entry, argv: list[str] | None = None) -> int:
    """Exit status of ``entry(argv)``: 2 (and a one-line message) for a :class:`SafeJointsError`, 1 when it
    returns a dict with a non-zero ``failed``, else 0."""
    try:
        result = entry(argv)
    except SafeJointsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 1 if isinstance(result, dict) and result.get("failed") else 0


def yaml_mapping(text: str) -> dict[str, Any]:
    """An argparse ``type``: a YAML mapping such as ``'{probability: 0.1}'``."""
    import yaml

    value = yaml.safe_load(text)
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a YAML mapping. Got: {text!r}")
    return value


class _Renamed(argparse.Action):
    """A flag that was renamed: using it raises :class:`ParameterError` naming the new one."""

    def __init__(self, *args: Any, new: str, why: str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.new, self.why = new, why

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        raise ParameterError(f"{option_string} must be given as {self.new} ({self.why}). "
                             f"Got: {option_string} {values}")


def add_wbar_fraction(parser: argparse.ArgumentParser, help: str, default: float | None = None) -> None:
    """``--wbar-fraction`` (the disturbance bound as a fraction of ``ddq_max``). The old ``--wbar``
    is refused with a message, so that an absolute rad/s² value is never read as a fraction."""
    parser.add_argument("--wbar-fraction", type=float, default=default, help=help)
    parser.add_argument("--wbar", action=_Renamed, new="--wbar-fraction", help=argparse.SUPPRESS,
                        why="a fraction of ddq_max; wbar is the absolute bound in rad/s^2 in safe_joints")


def add_algo_kwargs(parser: argparse.ArgumentParser, algos: list[str] | None = None) -> None:
    """``--ppo KEY=VALUE``, ``--sac KEY=VALUE``, ... (repeatable), one per algorithm."""
    for name in algos or list(ALGOS):
        parser.add_argument(f"--{name}", action="append", metavar="KEY=VALUE",
                            help=f"{ALGOS[name].class_name} keyword argument or n_envs (repeatable)")


def algo_kwargs(args: argparse.Namespace) -> dict[str, dict[str, Any] | None]:
    """``{"ppo": {...} or None, "sac": ..., ...}`` from the flags of :func:`add_algo_kwargs`."""
    return {name: parse_assignments(getattr(args, name, None), f"--{name}") or None for name in ALGOS}
