"""The paper's single-joint experiment as a table: which bounds keep the joint within its limits?

One joint, q in [-2, 2] rad, dq_max = 5 rad/s, ddq_max = 10 rad/s², dt = 0.1 s (Zanolli & Del Prete
2022, Sec. IV-A). Each step commands an acceleration inside the bounds of the method under test; the
joint receives that acceleration plus a disturbance w with |w| <= wbar = 0.33 ddq_max, held over the
step, and is integrated exactly. Methods:

* naive      one-step bounds (paper eq. 2): the end of the step within the limits, no disturbance;
* viability  Del Prete 2018: continuous-time position bounds and a viable next state, no disturbance;
* robust     Zanolli & Del Prete 2022: the same, robust to every |w| <= wbar.

Target: no violation in any robust rollout, printed as ``target: robust violating steps == 0
measured: ...  verdict: met|missed``. ``train.reproduce_paper`` runs the paper's figures (commanding the
upper bound, uniform and +wbar disturbances); this table adds the adversarial disturbance
``wbar sign(dq)`` and the bang-bang command, which it does not run.

Usage: ``python -m benchmarks.safety.single_joint_comparison [--steps N] [--seed S] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import sys
import time

from benchmarks import harness
from envs.joint_sim import VIOLATION_TOL, rollout
from safe_joints import JointLimits, max_wbar

SCRIPT = "benchmarks.safety.single_joint_comparison"

LIMITS = dict(q_min=-2.0, q_max=2.0, dq_max=5.0, ddq_max=10.0)
DT = 0.1
WBAR_FRACTION = 0.33
METHODS = ("naive", "viability", "robust")
DISTURBANCES = (
    ("max", "+wbar every step"),
    ("uniform", "uniform in [-wbar, wbar]"),
    ("adversarial", "wbar * sign(dq)"),
)
COMMANDS = (
    ("upper", "always the upper bound"),
    ("bang_bang", "upper/lower in random runs"),
)


def _over(x: float) -> str:
    """An overshoot for the table; rounding-level values (not counted as violations) show as ``<tol``."""
    if x == 0.0:
        return "0"
    if x <= VIOLATION_TOL:
        return f"<{VIOLATION_TOL:g}"
    return f"{x:.3g}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=10_000, help="control steps per rollout (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random disturbances and run lengths")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error("--steps must be a positive integer")

    limits = JointLimits(**LIMITS)
    wbar = WBAR_FRACTION * float(limits.ddq_max[0])
    assert wbar <= max_wbar(limits, DT)[0]
    report = harness.Report(SCRIPT, argv)
    print(__doc__.split("\n\n")[0])
    print(f"Joint: q in [{LIMITS['q_min']:g}, {LIMITS['q_max']:g}] rad, dq_max = {LIMITS['dq_max']:g} rad/s, "
          f"ddq_max = {LIMITS['ddq_max']:g} rad/s², dt = {DT:g} s; disturbance bound wbar = {wbar:g} rad/s² "
          f"({WBAR_FRACTION:g} ddq_max); {args.steps:,} steps per row, starting at rest at q = 0.")
    print("A *violation* is a step during which, at any instant (checked in continuous time, not only at the")
    print(f"step ends), the position leaves [q_min, q_max] or |velocity| exceeds dq_max by more than "
          f"{VIOLATION_TOL:g}.")
    print("naive/viability assume no disturbance; robust assumes |w| <= wbar. Expected: robust has no violations.")
    print()

    header = ("method", "disturbance", "command", "pos. viol. steps", "vel. viol. steps", "max pos. over [rad]",
              "max vel. over [rad/s]")
    rows, results = [], []
    t0 = time.perf_counter()
    for method in METHODS:
        for dist, dist_text in DISTURBANCES:
            for cmd, cmd_text in COMMANDS:
                res = rollout(limits, DT, args.steps, method=method, wbar=wbar, disturbance=dist, command=cmd,
                              q0=0.0, dq0=0.0, seed=args.seed)
                results.append([method, dist, cmd, int(res.pos_violation_steps), int(res.vel_violation_steps),
                                float(res.max_pos_overshoot), float(res.max_vel_overshoot)])
                rows.append((method, dist_text, cmd_text, f"{res.pos_violation_steps:,}",
                             f"{res.vel_violation_steps:,}", _over(res.max_pos_overshoot),
                             _over(res.max_vel_overshoot)))
    elapsed = time.perf_counter() - t0

    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    align = ("<", "<", "<", ">", ">", ">", ">")

    def line(cells):
        return "  ".join(f"{c:{a}{w}}" for c, a, w in zip(cells, align, widths, strict=True))

    print(line(header))
    print("  ".join("-" * w for w in widths))
    previous = None
    for r in rows:
        if previous is not None and r[0] != previous:
            print()
        print(line(r))
        previous = r[0]
    print()
    print(f"{len(rows)} rollouts of {args.steps:,} steps in {elapsed:.1f} s.")
    report.table("rollouts", ["method", "disturbance", "command", "pos_violation_steps", "vel_violation_steps",
                              "max_pos_overshoot_rad", "max_vel_overshoot_rad_s"], results, printed=False)
    robust_bad = sum(r[3] + r[4] for r in results if r[0] == "robust")
    report.target("robust violating steps", robust_bad, "==", 0, fmt="d")
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
