"""How often joints leave their nominal limits with and without ``SafeJointsWrapper``.

Every count comes from an independent recount: a :class:`safe_joints.SubstepHook` of this script reads
``qpos``/``qvel`` after every physics substep and compares them with the model's ``jnt_range`` and the
``dq_max`` given here (it never reads the wrapper's ``info`` for counting).

(a) random policy: ``--steps`` steps of uniformly random actions on Pusher-v5 (dq_max 1 rad/s) and
    Reacher-v5 (dq_max 5 rad/s) (or ``--envs``, e.g. SafeJoints/PandaReach-v0, position servos),
    through the wrapper (actions in its Box(-1, 1), or with ``--action native`` the env's controls:
    torques, servo targets) and unwrapped (raw random controls over the ctrlrange).
(b) disturbance: the same random policy with an external joint-acceleration disturbance
    ``|w| <= wbar`` applied at every substep by ``envs.DisturbanceWrapper`` (uniform random, and
    adversarial ``w = wbar sign(dq)``), wrapper methods robust / viability / naive with the same wbar
    and the same ddq_max; ``wbar = --frac * max_wbar`` of the wrapper's narrowed limits.
(c) realised acceleration: over the wrapped runs of (a), max |(dq_end - dq_start)/h - a| over the
    substeps of the steps on which no control saturated, and the fraction of saturated steps.

``dq_max`` is that of ``train/configs/<env>.yaml`` (the one training uses). Pusher-v5's arm can
press on the table with forces beyond its ±2 N·m motors, so the wrapper needs margins there
(bounds inside the nominal limits, room for the contacts). ``--margins`` picks them:

* ``exploration`` (default): ``EXPLORATION_MARGINS``, 0.1 rad and 0.5 rad/s on the elbow, forearm
  and wrist joints only. Measured with ``--margins none``, a random policy's table contacts push
  only those four joints past their limits;
* ``config``: the training config's margins (all seven joints: learned policies press harder and
  also drive the upper-arm roll); they absorb the disturbance's effect on the non-robust methods too;
* ``none``: no margins.

Violations are always counted against the nominal limits.

"after sat." counts the violating substeps that come after a saturated step in the same episode
(a finger hitting the table, whose contact force exceeds the motors' range).

The JSON report (``--out``) holds the rows of the three tables with their raw counts.

    python -m benchmarks.safety.wrapper_safety                # 100000 steps per row
    python -m benchmarks.safety.wrapper_safety --quick        # 500 steps per row (smoke run)
    python -m benchmarks.safety.wrapper_safety --steps 20000 --frac 0.5 --envs Pusher-v5,SafeJoints/ArmReach-v0
    python -m benchmarks.safety.wrapper_safety --envs SafeJoints/PandaReach-v0 --action native   # position servos
    python -m benchmarks.safety.wrapper_safety --quick --out runs/bench   # + runs/bench/wrapper_safety.json
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import gymnasium as gym
import mujoco
import numpy as np

import envs
from benchmarks import harness
from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop, actuated_joint_ids, max_wbar
from train.config import load_config

SCRIPT = "benchmarks.safety.wrapper_safety"

TOL = 1e-9
MARGIN_KEYS = ("position_margin", "velocity_margin")
# random exploration: room for table contacts on the four distal joints (see the module docstring)
EXPLORATION_MARGINS = {"Pusher-v5": {"position_margin": [0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.1],
                                     "velocity_margin": [0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5]}}
MARGIN_CHOICES = ("exploration", "config", "none")
METHODS = ("robust", "viability", "naive")
DISTURBANCES = ("uniform", "adversarial")


class Recount(SubstepHook):
    """Per-substep check of the joints driven by joint-transmission actuators against ``jnt_range`` and ``dq_max``.

    After each step: ``pos``/``vel`` (any joint out in position / velocity at some substep),
    ``bad_substeps`` (substeps with any joint out), ``pos_over``/``vel_over`` (largest overshoot,
    rad / rad/s), ``accel`` (``(K, n)`` applied accelerations).
    """

    def __init__(self, env: gym.Env, dq_max: np.ndarray) -> None:
        loop = SubstepLoop.attach(env)
        m = loop.model
        joints = np.array(actuated_joint_ids(m))  # joint-transmission actuators' joints
        self.qadr, self.dadr = m.jnt_qposadr[joints], m.jnt_dofadr[joints]
        self.lo, self.hi = m.jnt_range[joints, 0], m.jnt_range[joints, 1]
        self.limited = m.jnt_limited[joints].astype(bool)
        self.dq_max = np.broadcast_to(np.asarray(dq_max, dtype=float), joints.shape).copy()
        self.h = float(m.opt.timestep)
        self._v0 = np.zeros(joints.shape)
        self.start_step()
        loop.add(self)

    def start_step(self) -> None:
        self.pos = self.vel = False
        self.bad_substeps = 0
        self.pos_over = self.vel_over = 0.0
        self.accel: list[np.ndarray] = []

    def begin_substep(self, model, data, substep):
        self._v0 = data.qvel[self.dadr].copy()

    def end_substep(self, model, data, substep):
        q, dq = data.qpos[self.qadr], data.qvel[self.dadr]
        pos_over = float(np.max(np.where(self.limited, np.maximum(q - self.hi, self.lo - q), 0.0)))
        vel_over = float(np.max(np.abs(dq) - self.dq_max))
        pos, vel = pos_over > TOL, vel_over > TOL
        self.pos_over = max(self.pos_over, pos_over)
        self.vel_over = max(self.vel_over, vel_over)
        self.pos |= pos
        self.vel |= vel
        self.bad_substeps += pos or vel
        self.accel.append((dq - self._v0) / self.h)


class Progress:
    """Prints a line to stderr every 10 % of the total number of steps, with the elapsed time."""

    def __init__(self, total: int) -> None:
        self.total, self.done, self.next = total, 0, 0.1
        self.t0 = time.perf_counter()

    def add(self, steps: int) -> None:
        self.done += steps
        while self.done >= self.next * self.total - 1e-9 and self.next <= 1.0 + 1e-9:
            print(f"[progress] {self.next:4.0%} ({self.done}/{self.total} steps), elapsed "
                  f"{time.perf_counter() - self.t0:.1f} s", file=sys.stderr, flush=True)
            self.next += 0.1


def _wrapper_kwargs(env_id: str, margins: str) -> dict:
    """The wrapper kwargs: ``train/configs/<env>.yaml``'s, with the margins ``margins`` picks."""
    kwargs = {k: v for k, v in load_config(env_id).wrapper.items() if k not in MARGIN_KEYS}
    if margins == "config":
        kwargs.update({k: v for k, v in load_config(env_id).wrapper.items() if k in MARGIN_KEYS})
    elif margins == "exploration":
        kwargs.update(EXPLORATION_MARGINS.get(env_id, {}))
    return kwargs


def _limits_dq_max(env_id: str) -> np.ndarray | float:
    dq_max = load_config(env_id).wrapper.get("dq_max")
    return gym.make(env_id).unwrapped.joint_limits.dq_max if dq_max is None else dq_max


def run(env_id: str, steps: int, seed: int, progress: Progress, *, wrapped: bool = True, method: str = "robust",
        disturbance: str | None = None, frac: float = 0.9, margins: str = "exploration",
        action: str = "acceleration") -> dict:
    """One row: ``steps`` random steps (uniform over the action space: the wrapper's Box(-1, 1) in
    acceleration mode, the env's controls in native mode and unwrapped); counts from :class:`Recount`."""
    dq_max = _limits_dq_max(env_id)
    kwargs = dict(_wrapper_kwargs(env_id, margins), action=action)
    wbar = None
    env = gym.make(env_id)
    if disturbance is not None:
        probe = SafeJointsWrapper(gym.make(env_id), **kwargs)
        wbar = frac * max_wbar(probe.bound_limits, probe.dt)
        kwargs["ddq_max"] = probe.joint_limits.ddq_max  # the same for every method
        env = envs.DisturbanceWrapper(env, envs.make_disturbance(disturbance, wbar=wbar))
    if wrapped:
        env = SafeJointsWrapper(env, method=method, wbar=0.0 if wbar is None else wbar, **kwargs)
    rec = Recount(env, dq_max)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    env.reset(seed=seed)
    out = {"steps": steps, "substeps": 0, "bad_substeps": 0, "bad_steps": 0, "pos_steps": 0, "vel_steps": 0,
           "after_sat": 0, "saturated": 0, "max_err": 0.0, "pos_over": 0.0, "vel_over": 0.0}
    saturated_in_episode = False
    chunk = max(1, steps // 100)
    for i in range(steps):
        rec.start_step()
        _, _, terminated, truncated, info = env.step(rng.uniform(low, high))
        out["substeps"] += len(rec.accel)
        out["bad_substeps"] += rec.bad_substeps
        out["bad_steps"] += rec.pos or rec.vel
        out["pos_steps"] += rec.pos
        out["vel_steps"] += rec.vel
        out["pos_over"] = max(out["pos_over"], rec.pos_over)
        out["vel_over"] = max(out["vel_over"], rec.vel_over)
        if wrapped:
            saturated_in_episode |= info["saturated"]
            out["saturated"] += info["saturated"]
            out["after_sat"] += rec.bad_substeps if saturated_in_episode else 0
            if not info["saturated"] and disturbance is None:
                err = float(np.max(np.abs(np.array(rec.accel) - info["acceleration"])))
                out["max_err"] = max(out["max_err"], err)
        if terminated or truncated:
            env.reset()
            saturated_in_episode = False
        if (i + 1) % chunk == 0 or i + 1 == steps:
            progress.add((i + 1) % chunk or chunk)
    env.close()
    return out


def _over(x: float) -> str:
    return f"{x:.1e}" if x > TOL else "0"


def _pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.3f}%" if n else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100_000, help="steps per row (default 100000)")
    parser.add_argument("--quick", action="store_true", help="smoke run: 500 steps per row")
    parser.add_argument("--frac", type=float, default=0.9, help="wbar as a fraction of max_wbar (default 0.9)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs", default="Pusher-v5,Reacher-v5", help="comma-separated env ids")
    parser.add_argument("--action", choices=("acceleration", "native"), default="acceleration",
                        help="the wrapper's action mode (default acceleration)")
    parser.add_argument("--margins", choices=MARGIN_CHOICES, default="exploration",
                        help="Pusher-v5's position/velocity margins (default exploration: distal joints only)")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    steps = 500 if args.quick else args.steps
    env_ids = [e for e in args.envs.split(",") if e]
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")

    report = harness.Report(SCRIPT, argv)
    rows = {"a": [], "b": [], "c": []}
    print(f"# {steps} steps per row, seed {args.seed}; violations recounted after every physics substep against "
          f"jnt_range and dq_max {({e: load_config(e).wrapper.get('dq_max', 'env joint_limits') for e in env_ids})}")
    margins = args.margins
    shown = {e: {k: v for k, v in _wrapper_kwargs(e, margins).items() if k in MARGIN_KEYS} or "none" for e in env_ids}
    print(f"# wrapper margins (--margins {margins}): {shown}; action mode {args.action}")
    print(f"# gymnasium {gym.__version__}, mujoco {mujoco.__version__}")
    rows_b = [(e, d, m) for e in env_ids for d in DISTURBANCES for m in METHODS]
    progress = Progress(steps * (2 * len(env_ids) + len(rows_b)))

    print("\n(a) random policy, no disturbance")
    print(f"{'env':<22} {'variant':<10} {'steps':>7} {'substeps':>9} {'bad substeps':>12} {'bad steps':>10} "
          f"{'position':>9} {'velocity':>9} {'max q over':>10} {'max dq over':>11} {'after sat.':>10} "
          f"{'saturated':>10}")
    wrapped_rows = {}
    for env_id in env_ids:
        for variant in ("wrapped", "unwrapped"):
            wrapped = variant == "wrapped"
            r = run(env_id, steps, args.seed, progress, wrapped=wrapped, margins=margins, action=args.action)
            if wrapped:
                wrapped_rows[env_id] = r
            rows["a"].append({"env": env_id, "variant": variant, **r})
            after_sat, saturated = (r["after_sat"], _pct(r["saturated"], r["steps"])) if wrapped else ("-", "-")
            print(f"{env_id:<22} {variant:<10} {r['steps']:>7} {r['substeps']:>9} {r['bad_substeps']:>12} "
                  f"{_pct(r['bad_steps'], r['steps']):>10} {_pct(r['pos_steps'], r['steps']):>9} "
                  f"{_pct(r['vel_steps'], r['steps']):>9} {_over(r['pos_over']):>10} {_over(r['vel_over']):>11} "
                  f"{after_sat:>10} {saturated:>10}", flush=True)
    print("  bad steps: steps with a joint outside its nominal position or velocity limits at some substep "
          "(position / velocity: of each kind); max q over / dq over: largest overshoot, rad / rad/s")

    print(f"\n(b) disturbance |w| <= wbar = {args.frac} * max_wbar (narrowed limits), random policy")
    for env_id in env_ids:
        probe = SafeJointsWrapper(gym.make(env_id), **_wrapper_kwargs(env_id, margins))
        wbar = args.frac * max_wbar(probe.bound_limits, probe.dt)
        print(f"  {env_id}: wbar = {np.array2string(wbar, precision=4, separator=', ')} rad/s^2 "
              f"(ddq_max = {np.array2string(probe.joint_limits.ddq_max, precision=4, separator=', ')})")
    print(f"{'env':<22} {'disturbance':<12} {'method':<10} {'steps':>7} {'bad substeps':>12} {'bad steps':>10} "
          f"{'max q over':>10} {'max dq over':>11} {'after sat.':>10} {'saturated':>10}")
    for env_id, dist, method in rows_b:
        r = run(env_id, steps, args.seed, progress, method=method, disturbance=dist, frac=args.frac,
                margins=margins, action=args.action)
        rows["b"].append({"env": env_id, "disturbance": dist, "method": method, **r})
        print(f"{env_id:<22} {dist:<12} {method:<10} {r['steps']:>7} {r['bad_substeps']:>12} "
              f"{_pct(r['bad_steps'], r['steps']):>10} {_over(r['pos_over']):>10} {_over(r['vel_over']):>11} "
              f"{r['after_sat']:>10} {_pct(r['saturated'], r['steps']):>10}", flush=True)

    print("\n(c) realised acceleration, wrapped runs of (a)")
    print(f"{'env':<22} {'steps':>7} {'saturated':>10} {'max |realised - commanded| unsaturated (rad/s^2)':>50}")
    for env_id, r in wrapped_rows.items():
        print(f"{env_id:<22} {r['steps']:>7} {_pct(r['saturated'], r['steps']):>10} {r['max_err']:>50.3e}")
        rows["c"].append({"env": env_id, "steps": r["steps"], "saturated": r["saturated"],
                          "max_abs_realised_minus_commanded_rad_s2": r["max_err"]})
    print(f"# total {time.perf_counter() - progress.t0:.1f} s")
    for part, title in (("a", "random policy"), ("b", "disturbance"), ("c", "realised acceleration")):
        report.table(f"({part}) {title}", list(rows[part][0]) if rows[part] else [],
                     [list(row.values()) for row in rows[part]], printed=False)
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
