"""Where Pusher-v5's small velocity overshoots under a worst-case disturbance come from.

Setting (that of ``benchmarks/safety/wrapper_safety.py`` (b), same ``--margins``): Pusher-v5 wrapped with
the training config's ``dq_max`` (1 rad/s) and, by default, the exploration margins (0.1 rad and
0.5 rad/s on the four distal joints, so the fingertip reaches the table and the object), method
robust, ``wbar = --frac * max_wbar`` of the wrapper's narrowed limits, the adversarial disturbance
``w = wbar sign(dq)`` of ``envs.DisturbanceWrapper`` at every substep, random actions
(``--policy uniform``: a new one every step, rarely reaching a contact; ``held``, the default: a new
one every 25 steps). The bounds let the worst case reach the narrowed velocity limit
``dq_max - velocity_margin`` exactly, so any acceleration beyond ``commanded + wbar`` shows as an
overshoot of that limit.

A :class:`Probe` hook of this script (added after the wrapper's controller, so it sees the controls
the controller set) measures at every substep, on the controlled joints:

* ``err``: realised acceleration ``(dq_end - dq_start) / h`` minus the commanded one plus this
  substep's disturbance sample, rad/s²;
* ``excess``: ``|realised - commanded| - wbar``: the disturbance the joints actually got, beyond the
  bound the wrapper was given;
* ``ratio``: ``|realised - commanded| / (sqrt((M^-1)_jj) ||w||_M)`` (``M`` with the implicit
  damping added): MuJoCo's soft constraints are a convex cost on the accelerations, so the forward
  dynamics is a proximal map, nonexpansive in the ``M``-norm, and a force disturbance ``M w`` can move
  joint ``j``'s acceleration by at most ``sqrt((M^-1)_jj) ||w||_M``; a ratio <= 1 checks that bound;
* the substep's kind: ``free`` (no constraint on a controlled dof), ``constrained`` (a controlled
  dof in a constraint island with no uncontrolled dof: the fingertip on the table) or ``coupled`` (the
  island also holds an uncontrolled dof: the fingertip touching the object);
* the overshoot of the narrowed velocity limit after the substep, rad/s.

Steps on which a control saturated are left out (the guarantee does not cover them), and so are the
first steps of each episode, while the wrapper brings the start state (Pusher-v5 starts at rest on
position limits, outside the narrowed ones) back inside the robust kernel (``info["recovering"]``).

Variants (``--variant``, each from the same seed):

* ``baseline``: the model as shipped (Newton solver, ``opt.iterations`` 20, ``opt.tolerance`` 1e-8);
* ``tight``: ``opt.iterations`` 1000, ``opt.tolerance`` 1e-15 (the forward solver converges fully);
* ``refine``: in coupled substeps the probe iterates the controller's coupled-body refinement
  (forward solve with the controls found -> the other dofs' accelerations -> ``mj_invConstraint`` ->
  controls) ``--refinements`` more times and overwrites ``data.ctrl``;
* ``tight+refine``: both.

``--trace K`` prints, for the first K coupled substeps, the refinement's residual (forward-solve
acceleration minus target) before each of 30 more rounds, computed on a copy of the data.

One-off investigation (docs/notes/lifecycle.md), kept to rerun it, not part of the benchmark suite.
Run from the repository root with the project installed (``pip install -e .``); it puts the root on
``sys.path`` for ``benchmarks.safety.wrapper_safety``, whose wrapper arguments it reuses::

    python docs/dev/investigations/pusher_residual.py                               # all variants, 5000 steps each
    python docs/dev/investigations/pusher_residual.py --steps 6000 --frac 0 --trace 3 --variant baseline
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository root: benchmarks

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from benchmarks.safety.wrapper_safety import MARGIN_CHOICES, _wrapper_kwargs  # noqa: E402  (same wrapper arguments)
from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop, max_wbar  # noqa: E402

ENV_ID = "Pusher-v5"
VARIANTS = ("baseline", "tight", "refine", "tight+refine")
KINDS = ("free", "constrained", "coupled")
POLICIES = ("uniform", "held")
HOLD = 25  # steps a "held" random action is kept: the arm travels far enough to touch the table and object


def refine(model, data, damping, dofs, acts, gain, commanded, rounds: int) -> list[float]:
    """``rounds`` more rounds of the controller's coupled-body refinement, in Python, from the controls in
    ``data.ctrl`` (overwritten): forward solve with the controls -> the other dofs' accelerations ->
    ``mj_invConstraint`` at (commanded, those) -> controls. Returns, before each round and after the last,
    the largest ``|forward-solve acceleration - commanded|`` on the controlled dofs, rad/s²."""
    nv = model.nv
    accel = np.zeros(nv)
    accel[dofs] = commanded
    force = np.zeros(nv)
    mujoco.mj_mulM(model, data, force, accel)
    damped = np.zeros(nv)
    damped[dofs] = damping[dofs] * accel[dofs]
    shift = np.zeros(nv)  # the forward solver sees the continuous-time acceleration a + M^-1 (h d a)
    mujoco.mj_solveM(model, data, shift.reshape(1, -1), damped.reshape(1, -1))
    target = accel[dofs] + shift[dofs]
    residuals = []
    for r in range(rounds + 1):
        mujoco.mj_fwdActuation(model, data)
        mujoco.mj_fwdAcceleration(model, data)
        mujoco.mj_fwdConstraint(model, data)  # the accelerations under the current controls
        residuals.append(float(np.abs(data.qacc[dofs] - target).max()))
        if r == rounds:
            break
        data.qacc[dofs] = target
        mujoco.mj_invConstraint(model, data)
        tau = force[dofs] + damped[dofs] + data.qfrc_bias[dofs] - data.qfrc_passive[dofs] - data.qfrc_constraint[dofs]
        data.ctrl[acts] = tau / gain[acts]
    return residuals


class Probe(SubstepHook):
    """Per-substep acceleration error, substep kind and velocity overshoot (see the module docstring)."""

    def __init__(self, env: SafeJointsWrapper, disturbance_hook: SubstepHook, dq_cap: np.ndarray,
                 refinements: int, trace: int = 0) -> None:
        self.loop = SubstepLoop.attach(env)
        self.wbar = env.wbar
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
        self.trace = trace
        self.traces: list[list[float]] = []
        self.commanded = np.zeros(len(self.dofs))
        self.rows: list[tuple[str, np.ndarray, float, float]] = []
        self._mass = np.zeros((m.nv, m.nv))
        self.loop.add(self)

    def begin_substep(self, model, data, substep):
        self.commanded = self.controller.arrays.accel[self.dofs].copy()  # the projected command it holds
        self._dq0 = data.qvel[self.dofs].copy()
        self._w = self.disturbance_hook.w_full[self.dofs].copy()
        # the contraction bound of a disturbance passed through convex soft constraints, per controlled joint:
        # sqrt((M^-1)_jj) ||w||_M with M the inertia plus the implicit damping the integrator adds
        mujoco.mj_fullM(model, data, self._mass)
        self._mass += np.diag(self.loop.implicit_diagonal)
        w_full = self.disturbance_hook.w_full
        norm = float(np.sqrt(max(w_full @ self._mass @ w_full, 0.0)))
        self._contraction = np.sqrt(np.diag(np.linalg.inv(self._mass))[self.dofs]) * norm
        island = data.dof_island if data.nisland else np.full(model.nv, -1)
        own = {int(island[d]) for d in self.dofs} - {-1}
        self._kind = "free" if not own else ("coupled" if any(int(island[o]) in own for o in self.others)
                                             else "constrained")

    def apply(self, model, data):
        if self._kind != "coupled":
            return
        if len(self.traces) < self.trace:  # on a copy of the data: the controller's controls, then 30 rounds
            copy = mujoco.MjData(model)
            mujoco.mj_copyData(copy, model, data)
            self.traces.append(refine(model, copy, self.loop.implicit_diagonal, self.dofs, self.acts, self.gain,
                                      self.commanded, 30))
        if self.refinements:
            refine(model, data, self.loop.implicit_diagonal, self.dofs, self.acts, self.gain, self.commanded,
                   self.refinements)

    def end_substep(self, model, data, substep):
        dq = data.qvel[self.dofs]
        realised = (dq - self._dq0) / self.h
        err = realised - (self.commanded + self._w)
        effective = np.abs(realised - self.commanded)  # the disturbance the joints actually got
        excess = float(np.max(effective - self.wbar))
        moved = self._contraction > 0  # no disturbance: no ratio
        ratio = float(np.max(effective[moved] / self._contraction[moved])) if moved.any() else 0.0
        over = float(np.max(np.abs(dq) - self.dq_cap))
        self.rows.append((self._kind, err, excess, ratio, over))


def run(variant: str, steps: int, seed: int, frac: float, refinements: int, margins: str, policy: str,
        trace: int = 0) -> dict:
    kwargs = _wrapper_kwargs(ENV_ID, margins)
    env = gym.make(ENV_ID)
    model = env.unwrapped.model
    if "tight" in variant:
        model.opt.iterations, model.opt.tolerance = 1000, 1e-15
    probe_wrapper = SafeJointsWrapper(gym.make(ENV_ID), **kwargs)
    wbar = frac * max_wbar(probe_wrapper.bound_limits, probe_wrapper.dt)
    kwargs["ddq_max"] = probe_wrapper.joint_limits.ddq_max
    dist = envs.DisturbanceWrapper(env, envs.make_disturbance("adversarial", wbar=wbar))
    wrapped = SafeJointsWrapper(dist, method="robust", wbar=wbar, **kwargs)
    probe = Probe(wrapped, dist._hook, wrapped.bound_limits.dq_max, refinements if "refine" in variant else 0,
                  trace)
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    stats = {k: {"substeps": 0, "max_err": 0.0, "excess": -np.inf, "ratio": 0.0, "over": 0, "max_over": 0.0}
             for k in KINDS}
    excess_steps = overshoot_steps = overshoot_steps_with_excess = 0
    saturated_steps = recovering_steps = 0
    excess_in_episode = False
    for step in range(steps):
        probe.rows = []
        if policy == "uniform" or step % HOLD == 0:
            action = rng.uniform(-1.0, 1.0, wrapped.action_space.shape)
        _, _, terminated, truncated, info = wrapped.step(action)
        if info["saturated"]:
            saturated_steps += 1
        elif info["recovering"]:  # the start state is outside the narrowed limits: braking back inside
            recovering_steps += 1
        else:
            for kind, err, excess, ratio, over in probe.rows:
                s = stats[kind]
                s["substeps"] += 1
                s["max_err"] = max(s["max_err"], float(np.abs(err).max()))
                s["excess"] = max(s["excess"], excess)
                s["ratio"] = max(s["ratio"], ratio)
                s["over"] += over > 1e-9
                s["max_over"] = max(s["max_over"], over)
            step_excess = any(row[2] > 1e-9 for row in probe.rows)
            step_over = any(row[4] > 1e-9 for row in probe.rows)
            excess_in_episode |= step_excess
            excess_steps += step_excess
            overshoot_steps += step_over
            overshoot_steps_with_excess += step_over and excess_in_episode
        if terminated or truncated:
            wrapped.reset()
            excess_in_episode = False
    wrapped.close()
    return {"stats": stats, "saturated_steps": saturated_steps, "recovering_steps": recovering_steps, "wbar": wbar,
            "traces": probe.traces, "excess_steps": excess_steps, "overshoot_steps": overshoot_steps,
            "overshoot_steps_after_excess": overshoot_steps_with_excess}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frac", type=float, default=0.9, help="wbar as a fraction of max_wbar (default 0.9)")
    parser.add_argument("--refinements", type=int, default=10, help="extra refinement rounds (variant refine)")
    parser.add_argument("--margins", choices=MARGIN_CHOICES, default="exploration",
                        help="wrapper margins as in benchmarks/safety/wrapper_safety.py (default exploration)")
    parser.add_argument("--policy", choices=POLICIES, default="held",
                        help="uniform: a new random action every step; held (default): one every 25 steps")
    parser.add_argument("--trace", type=int, default=0,
                        help="print the refinement residual over 30 more rounds for the first TRACE coupled substeps")
    parser.add_argument("--variant", default=",".join(VARIANTS), help=f"comma-separated, among {VARIANTS}")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")
    command = shlex.join(["docs/dev/investigations/pusher_residual.py", *(sys.argv[1:] if argv is None else argv)])
    print(f"# command: python {command}")
    print(f"# {ENV_ID}, {args.steps} steps per variant, seed {args.seed}, adversarial disturbance at "
          f"{args.frac} * max_wbar, --margins {args.margins}, --policy {args.policy}; mujoco {mujoco.__version__}")
    print(f"{'variant':<14} {'kind':<12} {'substeps':>9} {'max |err| rad/s^2':>18} {'max excess':>11} "
          f"{'ratio':>6} "
          f"{'overshoots':>11} "
          f"{'max overshoot rad/s':>20} {'saturated':>10} {'recovering':>11} {'time s':>7}")
    for variant in args.variant.split(","):
        if variant not in VARIANTS:
            parser.error(f"--variant must be among {VARIANTS}. Got: {variant!r}")
        t0 = time.perf_counter()
        result = run(variant, args.steps, args.seed, args.frac, args.refinements, args.margins, args.policy,
                     args.trace)
        elapsed = time.perf_counter() - t0
        for kind in KINDS:
            s = result["stats"][kind]
            excess = f"{s['excess']:.3e}" if s["substeps"] else "-"
            print(f"{variant:<14} {kind:<12} {s['substeps']:>9} {s['max_err']:>18.3e} {excess:>11} {s['ratio']:>6.3f} "
                  f"{s['over']:>11} "
                  f"{max(s['max_over'], 0.0):>20.3e} {result['saturated_steps']:>10} {result['recovering_steps']:>11} "
                  f"{elapsed:>7.1f}", flush=True)
        print(f"  {variant}: steps with an effective disturbance beyond wbar {result['excess_steps']}, steps with an "
              f"overshoot {result['overshoot_steps']} (of them after such a step in the episode: "
              f"{result['overshoot_steps_after_excess']})")
        for i, residuals in enumerate(result["traces"]):
            shown = " ".join(f"{r:.1e}" for r in residuals)
            print(f"  trace {variant} coupled substep {i}: max |forward - commanded| (rad/s^2) by round: {shown}")
    print("  err: realised - (commanded + disturbance sample) acceleration on the controlled joints, rad/s^2")
    print("  max excess: largest |realised - commanded| - wbar (the disturbance the joints got beyond the wrapper's "
          "wbar), rad/s^2")
    print("  ratio: largest |realised - commanded| / (sqrt((M^-1)_jj) ||w||_M), the contraction bound of a force "
          "disturbance through soft constraints")
    print("  overshoots: substeps past the narrowed velocity limit dq_max - velocity_margin by more than 1e-9 rad/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
