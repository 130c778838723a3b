"""``safe-joints <subcommand> ...`` (also ``python -m train <subcommand> ...``): one entry point for the
train commands. Each subcommand runs the ``main(argv)`` of its module, whose own ``python -m train.<module>``
stays an alias; ``safe-joints <subcommand> --help`` lists its flags (shared meanings: :mod:`train.cli`).

Exit status: what the subcommand returns (0 success, 1 a failed check such as a violating robust sweep
cell), 2 with one line ``error: ...`` on stderr for bad input (an unknown subcommand, a bad or renamed
flag, an invalid setting).
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["SUBCOMMANDS", "main"]

#: subcommand -> (module of train, one-line summary)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "train": ("run", "train one run (--algo ppo|sac|td3, --method, --wbar-fraction, ...)"),
    "evaluate": ("evaluate", "violation statistics of a trained run folder"),
    "compare": ("compare", "methods x seeds in parallel, evaluation, tables and plots"),
    "sweep": ("safety_sweep", "envs x bounded disturbances x policies x methods, violations per substep"),
    "calibrate": ("calibrate", "measure the disturbance on the robust wrapper, recommend its wbar (rad/s^2)"),
    "paper": ("reproduce_paper", "the paper's single-joint and Baxter experiments: tables and figures"),
    "video": ("video_compare", "side-by-side none vs robust ArmReach-v0 video"),
    "plots": ("plots", "redraw the comparison figures of run folders"),
    "quickstart": ("quickstart", "a few-minute compare: robust vs none on ArmReach-v0"),
}
PROG = "safe-joints"


def usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    lines = [f"usage: {PROG} <subcommand> [flags]   ({PROG} <subcommand> --help for its flags)", "", "subcommands:"]
    lines += [f"  {name.ljust(width)}  {summary}" for name, (_, summary) in SUBCOMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run ``argv[0]``'s subcommand with the rest of ``argv``; the exit status (module docstring)."""
    from .cli import cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"error: {PROG} subcommand must be one of {list(SUBCOMMANDS)}. Got: {name!r}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"train.{SUBCOMMANDS[name][0]}")
    try:
        return cli(module.main, rest)
    except SystemExit as exc:  # argparse: --help (0) or a refused flag (2, its message already printed)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)


if __name__ == "__main__":
    sys.exit(main())
