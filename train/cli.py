"""Command-line pieces shared by the train commands, so that one flag has one meaning everywhere.

Every ``safe-joints <subcommand>`` (:mod:`train.__main__`) builds its parser with :func:`parser` and
the ``add_*`` helpers here:

* ``--env`` one Gymnasium id, ``--envs`` a comma-separated list of them (likewise ``--method`` /
  ``--methods``, ``--seed`` / ``--seeds``);
* ``--timesteps``: env steps of *training*; ``--steps``: env steps of anything else (a probe, a
  sweep cell, a simulation);
* ``--episodes``: evaluation episodes;
* ``--wbar-fraction``: the disturbance bound as a fraction of ``ddq_max`` (``wbar``, elsewhere, is
  always the absolute bound in rad/s²);
* ``--out``: always a folder; a command writing one file gives it a fixed name inside.

An old spelling (``--alpha``, ``--disturbance-fraction``, ``--eval-episodes``, ...) is refused with a
:class:`ParameterError` naming the new one. Bad input gives one line ``error: ...`` on stderr and
exit status 2 (:func:`cli`, and :class:`Parser` for what argparse itself refuses).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from safe_joints import ParameterError, SafeJointsError

from .algos import ALGOS
from .config import parse_assignments

__all__ = [
    "Parser",
    "add_algo_kwargs",
    "add_env",
    "add_envs",
    "add_episodes",
    "add_method",
    "add_methods",
    "add_out",
    "add_residual",
    "add_steps",
    "add_timesteps",
    "add_wbar_fraction",
    "add_wrapper",
    "algo_kwargs",
    "cli",
    "out_file",
    "parser",
    "renamed",
    "residual_kwargs",
    "wrapper_kwargs",
    "yaml_mapping",
]

DEFAULT_ENV = "SafeJoints/ArmReach-v0"
#: suffixes that make an ``--out`` value a file, not a folder
_FILE_SUFFIXES = (".json", ".gif", ".mp4", ".png", ".pdf", ".svg", ".csv", ".yaml", ".yml", ".txt", ".npz")


def cli(entry, argv: list[str] | None = None) -> int:
    """Exit status of ``entry(argv)``: 2 (and a one-line message) for a :class:`SafeJointsError`; an
    ``int`` it returns; 1 when it returns a dict with a non-zero ``failed``; else 0."""
    try:
        result = entry(argv)
    except SafeJointsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if isinstance(result, int) and not isinstance(result, bool):
        return result
    return 1 if isinstance(result, dict) and result.get("failed") else 0


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` without prefix abbreviations (``--env`` never stands for ``--envs``) whose
    errors are one line ``error: ...`` on stderr, exit status 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D102 - argparse's hook
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def parser(command: str, description: str | None, epilog: str | None = None) -> Parser:
    """The parser of ``safe-joints <command>`` (also ``python -m train.<module>``)."""
    return Parser(prog=f"safe-joints {command}", description=description, epilog=epilog)


class _Renamed(argparse.Action):
    """A flag that was renamed: using it raises :class:`ParameterError` naming the new one."""

    def __init__(self, *args: Any, new: str, why: str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.new, self.why = new, why

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        shown = " ".join(values) if isinstance(values, list) else values
        raise ParameterError(f"{option_string} must be given as {self.new} ({self.why}). "
                             f"Got: {option_string} {shown}".rstrip())


def renamed(parser: argparse.ArgumentParser, old: str, new: str, why: str, nargs: Any = None) -> None:
    """Refuse flag ``old`` with a message naming ``new`` (hidden from ``--help``)."""
    parser.add_argument(old, action=_Renamed, new=new, why=why, nargs=nargs, help=argparse.SUPPRESS)


def yaml_mapping(text: str) -> dict[str, Any]:
    """An argparse ``type``: a YAML mapping such as ``'{probability: 0.1}'``."""
    import yaml

    value = yaml.safe_load(text)
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a YAML mapping. Got: {text!r}")
    return value


def add_wbar_fraction(parser: argparse.ArgumentParser, help: str, default: float | None = None) -> None:
    """``--wbar-fraction`` (the disturbance bound as a fraction of ``ddq_max``). The old ``--wbar``,
    ``--alpha`` and ``--disturbance-fraction`` are refused with a message, so that an absolute rad/s²
    value is never read as a fraction."""
    parser.add_argument("--wbar-fraction", type=float, default=default, metavar="FRACTION", help=help)
    why = "a fraction of ddq_max; wbar is the absolute bound in rad/s^2 in safe_joints"
    for old in ("--wbar", "--alpha", "--disturbance-fraction"):
        renamed(parser, old, "--wbar-fraction", why)


def add_env(parser: argparse.ArgumentParser, default: str | None = DEFAULT_ENV) -> None:
    """``--env ID``: one Gymnasium id (``--envs`` refused: this command runs one env)."""
    parser.add_argument("--env", default=default, metavar="ID", help="Gymnasium id (default: %(default)s)")
    renamed(parser, "--envs", "--env", "this command takes one Gymnasium id")


def add_envs(parser: argparse.ArgumentParser, default: str, help: str = "comma-separated Gymnasium ids") -> None:
    """``--envs ID,ID``: a comma-separated list of Gymnasium ids (``--env`` refused with a message)."""
    parser.add_argument("--envs", default=default, metavar="IDS", help=f"{help} (default: %(default)s)")
    renamed(parser, "--env", "--envs", "this command takes a comma-separated list of Gymnasium ids")


def add_method(parser: argparse.ArgumentParser, help: str) -> None:
    """``--method NAME``: one safety method (``--methods`` refused with a message)."""
    parser.add_argument("--method", help=help)
    renamed(parser, "--methods", "--method", "this command takes one method")


def add_methods(parser: argparse.ArgumentParser, default: str, help: str = "comma-separated methods") -> None:
    """``--methods A,B``: a comma-separated list of safety methods (``--method`` refused with a message)."""
    parser.add_argument("--methods", default=default, help=f"{help} (default: %(default)s)")
    renamed(parser, "--method", "--methods", "this command takes a comma-separated list of methods")


def add_timesteps(parser: argparse.ArgumentParser, help: str, default: int | None = None) -> None:
    """``--timesteps N``: env steps of training (``--steps`` refused: it counts env steps outside training)."""
    parser.add_argument("--timesteps", type=int, default=default, metavar="N", help=help)
    renamed(parser, "--steps", "--timesteps", "training env steps; --steps counts env steps outside training")


def add_steps(parser: argparse.ArgumentParser, help: str, default: int | None = None) -> None:
    """``--steps N``: env (or simulation) steps outside training (``--timesteps`` refused with a message)."""
    parser.add_argument("--steps", type=int, default=default, metavar="N", help=help)
    renamed(parser, "--timesteps", "--steps", "env steps outside training; --timesteps counts training env steps")


def add_episodes(parser: argparse.ArgumentParser, help: str, default: int | None = None) -> None:
    """``--episodes N``: evaluation episodes (the old ``--eval-episodes`` refused with a message)."""
    parser.add_argument("--episodes", type=int, default=default, metavar="N", help=help)
    renamed(parser, "--eval-episodes", "--episodes", "evaluation episodes")


def _folder(text: str) -> str:
    path = Path(text)
    if path.suffix.lower() in _FILE_SUFFIXES or path.is_file():
        raise argparse.ArgumentTypeError(f"must be a folder (the command names its files inside). Got: {text!r}")
    return text


def add_out(parser: argparse.ArgumentParser, default: str | None, writes: str) -> None:
    """``--out DIR``: the output folder; ``writes`` says what goes into it (for ``--help``)."""
    shown = "" if default is None else f"; default: {default}"
    parser.add_argument("--out", type=_folder, default=default, metavar="DIR",
                        help=f"output folder ({writes}{shown})")


def out_file(folder: str | Path, name: str) -> Path:
    """``folder / name``, the folder created."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name


def add_wrapper(parser: argparse.ArgumentParser) -> None:
    """``--wrapper KEY=VALUE`` (repeatable): a SafeJointsWrapper keyword argument over the env's settings;
    read it with :func:`wrapper_kwargs`."""
    parser.add_argument("--wrapper", action="append", metavar="KEY=VALUE",
                        help="SafeJointsWrapper keyword argument, e.g. position_margin=0.25 (repeatable)")


def wrapper_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--wrapper`` assignments as a dict (empty when none was given)."""
    return parse_assignments(args.wrapper, "--wrapper")


def add_residual(parser: argparse.ArgumentParser) -> None:
    """``--residual KEY=VALUE`` (repeatable): a gain of the PD law the policy's action is added to
    (``TrainConfig.residual``, ``envs.ResidualAction``); read it with :func:`residual_kwargs`."""
    parser.add_argument("--residual", action="append", metavar="KEY=VALUE",
                        help="train a residual policy on the PD law on the clipped target: kp=16 (1/s², "
                             "required), kd=... (default 2 sqrt(kp)), scale=0.25 (how far the policy may move "
                             "the action, default 1); acceleration actions only (repeatable)")


def residual_kwargs(args: argparse.Namespace) -> dict[str, Any] | None:
    """The ``--residual`` assignments as a dict (None when none was given)."""
    return parse_assignments(getattr(args, "residual", None), "--residual") or None


def add_env_settings(parser: argparse.ArgumentParser) -> None:
    """``--config YAML`` (extra settings applied after train/configs/, e.g. an env's ``env_kwargs``) and
    ``--env-kwargs KEY=VALUE`` (repeatable, ``gymnasium.make`` keyword arguments); read the latter with
    :func:`env_kwargs`."""
    parser.add_argument("--config", metavar="YAML", help="extra YAML settings file, applied after train/configs/")
    parser.add_argument("--env-kwargs", action="append", metavar="KEY=VALUE", help="gymnasium.make keyword argument")


def env_kwargs(args: argparse.Namespace) -> dict[str, Any] | None:
    """The ``--env-kwargs`` assignments as a dict (None when none was given)."""
    return parse_assignments(args.env_kwargs, "--env-kwargs") or None


def add_algo_kwargs(parser: argparse.ArgumentParser, algos: list[str] | None = None) -> None:
    """``--ppo KEY=VALUE``, ``--sac KEY=VALUE``, ... (repeatable), one per algorithm."""
    for name in algos or list(ALGOS):
        parser.add_argument(f"--{name}", action="append", metavar="KEY=VALUE",
                            help=f"{ALGOS[name].class_name} keyword argument or n_envs (repeatable)")


def algo_kwargs(args: argparse.Namespace) -> dict[str, dict[str, Any] | None]:
    """``{"ppo": {...} or None, "sac": ..., ...}`` from the flags of :func:`add_algo_kwargs`."""
    return {name: parse_assignments(getattr(args, name, None), f"--{name}") or None for name in ALGOS}
