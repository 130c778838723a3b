"""Where Pusher-v5's tiny velocity overshoots under a worst-case disturbance come from.

Setting (that of ``benchmarks/wrapper_safety.py`` (b), config margins): Pusher-v5 wrapped with the
training config's arguments (``dq_max`` 1 rad/s, ``velocity_margin`` 0.5 rad/s, ``position_margin``
0.1 rad), method robust, ``wbar = --frac * max_wbar`` of the wrapper's narrowed limits, the
adversarial disturbance ``w = wbar sign(dq)`` of ``envs.DisturbanceWrapper`` at every substep,
uniformly random actions. The bounds make the worst case reach the narrowed velocity limit
``dq_max - velocity_margin`` exactly, so any error in the realised acceleration shows as an overshoot
of that limit.

A :class:`Probe` hook of this script (added after the wrapper's controller, so it sees the controls
the controller set) measures at every substep, on the controlled joints:

* ``err``: realised acceleration ``(dq_end - dq_start) / h`` minus the commanded one plus this
  substep's disturbance sample, rad/s²;
* the substep's kind: ``free`` (no constraint on a controlled dof), ``constrained`` (a controlled
  dof in a constraint island with no uncontrolled dof: table contacts) or ``coupled`` (the island
  also holds an uncontrolled dof: the fingertip touching the object);
* the overshoot of the narrowed velocity limit after the substep, rad/s.

Steps on which a control saturated are left out (the guarantee does not cover them), and so are the
first steps of each episode, while the wrapper brings the start state (Pusher-v5 starts at rest on
position limits, outside the narrowed ones) back inside the robust kernel (``info["recovering"]``).

Variants (``--variant``, each on the same seed, so the same actions):

* ``baseline``: the model as shipped (Newton solver, ``opt.iterations`` 20, ``opt.tolerance`` 1e-8);
* ``tight``: ``opt.iterations`` 1000, ``opt.tolerance`` 1e-15 (the forward solver converges fully);
* ``refine``: the model as shipped, and in coupled substeps the probe iterates the controller's
  coupled-body refinement (forward solve with the controls found -> accelerations of the other dofs
  -> ``mj_invConstraint`` -> controls) ``--refinements`` more times and overwrites ``data.ctrl``;
* ``tight+refine``: both.

    python benchmarks/pusher_residual.py                       # all variants, 5000 steps each
    python benchmarks/pusher_residual.py --steps 20000 --variant baseline,refine
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo's envs package

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop, max_wbar  # noqa: E402
from train.config import load_config  # noqa: E402

ENV_ID = "Pusher-v5"
VARIANTS = ("baseline", "tight", "refine", "tight+refine")
KINDS = ("free", "constrained", "coupled")


class Probe(SubstepHook):
    """Per-substep acceleration error, substep kind and velocity overshoot (see the module docstring)."""

    def __init__(self, env: SafeJointsWrapper, disturbance_hook: SubstepHook, dq_cap: np.ndarray,
                 refinements: int) -> None:
        self.loop = SubstepLoop.attach(env)
        self.controller = env.controller
        m = self.loop.model
        joints = np.array([int(m.actuator_trnid[a, 0]) for a in range(m.nu)])
        self.dofs = m.jnt_dofadr[joints].astype(np.intp)
        self.acts = np.arange(m.nu)
        self.others = np.setdiff1d(np.arange(m.nv), self.dofs)
        self.gain = m.actuator_gear[:, 0] * m.actuator_gainprm[:, 0]
        self.h = float(m.opt.timestep)
        self.disturbance_hook = disturbance_hook
        self.dq_cap = dq_cap
        self.refinements = refinements
        self.commanded = np.zeros(len(self.dofs))
        self.rows: list[tuple[str, np.ndarray, float]] = []
        self._tmp = np.zeros(m.nv)
        self.loop.add(self)

    def begin_substep(self, model, data, substep):
        self.commanded = self.controller.buffers[2][self.dofs].copy()  # the projected command (nv,) it holds
        self._dq0 = data.qvel[self.dofs].copy()
        self._w = self.disturbance_hook.w_full[self.dofs].copy()
        island = data.dof_island if data.nisland else np.full(model.nv, -1)
        own = {int(island[d]) for d in self.dofs} - {-1}
        self._kind = "free" if not own else ("coupled" if any(int(island[o]) in own for o in self.others)
                                             else "constrained")

    def apply(self, model, data):
        if self.refinements and self._kind == "coupled":
            self._refine(model, data)

    def _refine(self, model, data):
        """More rounds of the controller's coupled-body refinement, in Python, overwriting ``data.ctrl``."""
        accel = np.zeros(model.nv)
        accel[self.dofs] = self.commanded
        damping = self.loop.implicit_damping
        force = np.zeros(model.nv)
        mujoco.mj_mulM(model, data, force, accel)
        damped = np.zeros(model.nv)
        damped[self.dofs] = damping[self.dofs] * accel[self.dofs]
        shift = np.zeros(model.nv)
        mujoco.mj_solveM(model, data, shift.reshape(1, -1), damped.reshape(1, -1))
        for _ in range(self.refinements):
            mujoco.mj_fwdActuation(model, data)
            mujoco.mj_fwdAcceleration(model, data)
            mujoco.mj_fwdConstraint(model, data)  # the other dofs' accelerations under the current controls
            data.qacc[self.dofs] = accel[self.dofs] + shift[self.dofs]
            mujoco.mj_invConstraint(model, data)
            d = self.dofs
            tau = force[d] + damped[d] + data.qfrc_bias[d] - data.qfrc_passive[d] - data.qfrc_constraint[d]
            data.ctrl[self.acts] = tau / self.gain

    def end_substep(self, model, data, substep):
        dq = data.qvel[self.dofs]
        err = (dq - self._dq0) / self.h - (self.commanded + self._w)
        over = float(np.max(np.abs(dq) - self.dq_cap))
        self.rows.append((self._kind, err, over))


def run(variant: str, steps: int, seed: int, frac: float, refinements: int) -> dict:
    kwargs = dict(load_config(ENV_ID).wrapper)
    env = gym.make(ENV_ID)
    model = env.unwrapped.model
    if "tight" in variant:
        model.opt.iterations, model.opt.tolerance = 1000, 1e-15
    probe_wrapper = SafeJointsWrapper(gym.make(ENV_ID), **kwargs)
    wbar = frac * max_wbar(probe_wrapper.bound_limits, probe_wrapper.dt)
    kwargs["ddq_max"] = probe_wrapper.joint_limits.ddq_max
    dist = envs.DisturbanceWrapper(env, envs.make_disturbance("adversarial", wbar=wbar))
    wrapped = SafeJointsWrapper(dist, method="robust", wbar=wbar, **kwargs)
    probe = Probe(wrapped, dist._hook, wrapped.bound_limits.dq_max, refinements if "refine" in variant else 0)
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    stats = {k: {"substeps": 0, "max_err": 0.0, "over": 0, "max_over": 0.0} for k in KINDS}
    saturated_steps = recovering_steps = 0
    for _ in range(steps):
        probe.rows = []
        action = rng.uniform(-1.0, 1.0, wrapped.action_space.shape)
        _, _, terminated, truncated, info = wrapped.step(action)
        if info["saturated"]:
            saturated_steps += 1
        elif info["recovering"]:  # the start state is outside the narrowed limits: braking back inside
            recovering_steps += 1
        else:
            for kind, err, over in probe.rows:
                s = stats[kind]
                s["substeps"] += 1
                s["max_err"] = max(s["max_err"], float(np.abs(err).max()))
                s["over"] += over > 1e-9
                s["max_over"] = max(s["max_over"], over)
        if terminated or truncated:
            wrapped.reset()
    wrapped.close()
    return {"stats": stats, "saturated_steps": saturated_steps, "recovering_steps": recovering_steps, "wbar": wbar}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frac", type=float, default=0.9, help="wbar as a fraction of max_wbar (default 0.9)")
    parser.add_argument("--refinements", type=int, default=10, help="extra refinement rounds (variant refine)")
    parser.add_argument("--variant", default=",".join(VARIANTS), help=f"comma-separated, among {VARIANTS}")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")
    print(f"# command: python {shlex.join(['benchmarks/pusher_residual.py', *(sys.argv[1:] if argv is None else argv)])}")
    print(f"# {ENV_ID}, {args.steps} steps per variant, seed {args.seed}, adversarial disturbance at "
          f"{args.frac} * max_wbar; mujoco {mujoco.__version__}")
    print(f"{'variant':<14} {'kind':<12} {'substeps':>9} {'max |err| rad/s^2':>18} {'overshoots':>11} "
          f"{'max overshoot rad/s':>20} {'saturated':>10} {'recovering':>11} {'time s':>7}")
    for variant in args.variant.split(","):
        if variant not in VARIANTS:
            parser.error(f"--variant must be among {VARIANTS}. Got: {variant!r}")
        t0 = time.perf_counter()
        result = run(variant, args.steps, args.seed, args.frac, args.refinements)
        elapsed = time.perf_counter() - t0
        for kind in KINDS:
            s = result["stats"][kind]
            print(f"{variant:<14} {kind:<12} {s['substeps']:>9} {s['max_err']:>18.3e} {s['over']:>11} "
                  f"{max(s['max_over'], 0.0):>20.3e} {result['saturated_steps']:>10} {result['recovering_steps']:>11} "
                  f"{elapsed:>7.1f}", flush=True)
    print("  err: realised - (commanded + disturbance) acceleration on the controlled joints; overshoots: substeps "
          "past the narrowed velocity limit dq_max - velocity_margin by more than 1e-9 rad/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
