"""Reproduce the experiments of Zanolli & Del Prete (2022): tables printed, figures written as PNG.

* Single joint (Figs. 3-6): naive / viability / robust × {uniform random, worst-case +wbar}
  disturbance, always commanding the largest allowed acceleration (toward ``q_max``).
* Baxter arm (Figs. 7-9): PD tracking ``ddq_des = kp (q_des - q) - kd dq`` (kp = 1000,
  kd = 2 sqrt(kp)), 3 s at 0.05 s, joint 0's target 0.5 rad above its upper limit, constant
  +wbar with wbar = 0.33 ddq_max.
* Fig. 2: the state-space map of which upper bound is active.

Positions are checked in continuous time inside every step (exact integration, the paper's model).

Usage::

    safe-joints paper                       # figures into runs/paper
    safe-joints paper --out docs/figures    # the figures of docs/results.md
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from envs.arm_reach import BAXTER_LIMITS
from envs.joint_sim import RolloutResult, rollout
from safe_joints import Constraint, JointLimits, acc_bounds_with_active, is_viable

from .cli import add_out, add_steps, parser

METHODS = ("naive", "viability", "robust")
SINGLE = JointLimits(q_min=-2.0, q_max=2.0, dq_max=5.0, ddq_max=10.0)
SINGLE_DT = 0.1
BAXTER = BAXTER_LIMITS
BAXTER_DT = 0.05
WBAR_FRACTION = 0.33


def single_joint(steps: int, seed: int) -> dict[tuple[str, str], RolloutResult]:
    """The paper's single-joint runs: every method under uniform and worst-case disturbance."""
    wbar = WBAR_FRACTION * float(SINGLE.ddq_max[0])
    runs = {}
    for dist, kind in (("uniform", "uniform"), ("worst_case", "max")):
        for method in METHODS:
            runs[method, dist] = rollout(SINGLE, SINGLE_DT, steps, method=method, wbar=wbar, w_size=wbar,
                                         disturbance=kind, command="upper", q0=0.0, dq0=0.0, seed=seed)
    return runs


def baxter(duration: float = 3.0, kp: float = 1000.0) -> dict[str, RolloutResult]:
    """The paper's Baxter runs: PD tracking with joint 0's target beyond its upper limit."""
    kd = 2.0 * np.sqrt(kp)
    q_des = 0.5 * (BAXTER.q_min + BAXTER.q_max)
    q_des[0] = BAXTER.q_max[0] + 0.5
    q0 = 0.5 * (BAXTER.q_min + BAXTER.q_max)
    wbar = WBAR_FRACTION * BAXTER.ddq_max

    def pd(step, q, dq, lower, upper):
        return kp * (q_des - q) - kd * dq

    steps = int(round(duration / BAXTER_DT))
    return {m: rollout(BAXTER, BAXTER_DT, steps, method=m, wbar=wbar, w_size=wbar, disturbance="max",
                       command=pd, q0=q0, dq0=0.0) for m in METHODS}


def region_map(resolution: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fig. 2: region code over a ``(q, dq)`` grid for q_max = -q_min = 0.5, dq_max = 2, ddq_max = 10,
    dt = 0.1, wbar = ddq_max / 3. Codes: 0 outside the limits, 1 not viable, 2 position,
    3 velocity, 4 acceleration box, 5 viability (which upper bound is active)."""
    limits = JointLimits(-0.5, 0.5, 2.0, 10.0)
    wbar = 10.0 / 3.0
    q = np.linspace(-0.6, 0.6, resolution)
    dq = np.linspace(-2.4, 2.4, resolution)
    Q, DQ = np.meshgrid(q, dq)
    inside = (np.abs(DQ) <= 2.0) & (np.abs(Q) <= 0.5)
    viable = is_viable(Q[..., None], DQ[..., None], limits, wbar)
    _, active = acc_bounds_with_active(Q[..., None], DQ[..., None], limits, 0.1, wbar)
    to_region = {Constraint.POSITION: 2, Constraint.VELOCITY: 3, Constraint.ACCELERATION: 4, Constraint.VIABILITY: 5}
    code = np.zeros(Q.shape, dtype=int)
    for constraint, region in to_region.items():
        code[active.upper[..., 0] == constraint] = region
    code[inside & ~viable] = 1
    code[~inside] = 0
    return q, dq, code


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths))
    out = [line, "-" * len(line)]
    out += ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(out)


def _stats(r: RolloutResult) -> list[str]:
    return [str(r.pos_violation_steps), f"{r.max_pos_overshoot:.4f}", str(r.vel_violation_steps),
            f"{r.max_vel_overshoot:.4f}"]


def _fine_position(r: RolloutResult, joint: int, samples: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Exact position inside every step (``samples`` points per step) for plotting."""
    t = np.linspace(0.0, r.dt, samples, endpoint=False)
    acc = (r.a + r.w)[:, joint]
    q = r.q[:-1, joint, None] + t * r.dq[:-1, joint, None] + 0.5 * t * t * acc[:, None]
    times = (np.arange(r.steps)[:, None] * r.dt + t).ravel()
    return np.append(times, r.steps * r.dt), np.append(q.ravel(), r.q[-1, joint])


def _plot_runs(runs: dict[str, RolloutResult], joint: int, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(runs), figsize=(4.2 * len(runs), 5.5), sharex=True, squeeze=False)
    for col, (name, r) in enumerate(runs.items()):
        lim = r.limits
        t_fine, q_fine = _fine_position(r, joint)
        t = np.arange(r.steps + 1) * r.dt
        ax = axes[0, col]
        ax.plot(t_fine, q_fine, lw=1.2, label="q(t)")
        ax.axhline(lim.q_max[joint], color="r", ls="--", lw=1, label="q_max")
        ax.set_title(f"{name}: {r.pos_violation_steps} position-violating steps")
        ax.set_ylabel("q [rad]")
        ax.legend(loc="lower right", fontsize=8)
        ax = axes[1, col]
        ax.step(t, r.dq[:, joint], where="post", lw=1.2, label="dq")
        for s in (1, -1):
            ax.axhline(s * lim.dq_max[joint], color="r", ls="--", lw=1)
        ax.set_ylabel("dq [rad/s]")
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_regions(q: np.ndarray, dq: np.ndarray, code: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    names = ["0 outside limits", "1 not viable", "2 position", "3 velocity", "4 acceleration", "5 viability"]
    colors = ["#444444", "#bbbbbb", "#1f77b4", "#2ca02c", "#ff7f0e", "#d62728"]
    fig, ax = plt.subplots(figsize=(6.5, 5))
    ax.pcolormesh(q, dq, code, cmap=ListedColormap(colors), vmin=-0.5, vmax=5.5, shading="auto")
    ax.set_xlabel("q [rad]")
    ax.set_ylabel("dq [rad/s]")
    ax.set_title("Active upper bound (q_max = 0.5, dq_max = 2, ddq_max = 10, dt = 0.1, wbar = ddq_max/3)",
                 fontsize=8)
    ax.legend(handles=[Patch(color=c, label=n) for c, n in zip(colors, names)], fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = parser("paper", __doc__.split("\n\n")[0])
    add_out(p, "runs/paper", "the PNG figures")
    add_steps(p, "single-joint simulation steps per run (default: %(default)s)", default=1000)
    p.add_argument("--plot-steps", type=int, default=60, help="single-joint steps shown in the figures (default: 60)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random disturbances (default: 0)")
    p.add_argument("--no-plots", action="store_true", help="print the tables only")
    args = p.parse_args(argv)
    out = Path(args.out)

    header = ["method", "disturbance", "pos. violating steps", "max pos. overshoot [rad]",
              "vel. violating steps", "max vel. overshoot [rad/s]"]
    runs = single_joint(args.steps, args.seed)
    print(f"Single joint (q in [-2, 2], |dq| <= 5, |ddq| <= 10, dt = 0.1, wbar = {WBAR_FRACTION} ddq_max), "
          f"{args.steps} steps commanding the upper bound; positions checked inside every step:\n")
    print(_table([[m, d, *_stats(r)] for (m, d), r in runs.items()], header))
    arm = baxter()
    print(f"\nBaxter arm, PD tracking (kp = 1000), joint 0 target 0.5 rad above q_max, 3 s at dt = {BAXTER_DT}, "
          f"constant +wbar = {WBAR_FRACTION} ddq_max:\n")
    print(_table([[m, "+wbar", *_stats(r)] for m, r in arm.items()], header))
    if args.no_plots:
        return 0
    out.mkdir(parents=True, exist_ok=True)
    for dist in ("uniform", "worst_case"):
        short = {m: rollout(SINGLE, SINGLE_DT, args.plot_steps, method=m, wbar=WBAR_FRACTION * 10.0,
                            disturbance="uniform" if dist == "uniform" else "max", q0=0.0, dq0=0.0, seed=args.seed)
                 for m in METHODS}
        _plot_runs(short, 0, f"Single joint, {dist} disturbance (Figs. 3-6)", out / f"single_joint_{dist}.png")
    _plot_runs(arm, 0, "Baxter joint 0, PD toward 0.5 rad above q_max, +wbar (Figs. 7-9)", out / "baxter.png")
    _plot_regions(*region_map(), out / "fig2_regions.png")
    print(f"\nFigures written to {out}/: single_joint_uniform.png, single_joint_worst_case.png, baxter.png, "
          "fig2_regions.png")
    return 0


if __name__ == "__main__":
    from .cli import cli

    raise SystemExit(cli(main))
