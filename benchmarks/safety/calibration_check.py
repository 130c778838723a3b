"""Does a measured ``wbar`` keep the joints inside their limits?

Part 1 (injected): a disturbance ``w`` uniform in ``[-w_true, w_true]`` per joint and substep, added
by this script's own substep hook as the generalised force ``(M(q) + h D) w`` (``h D``: the damping
Euler treats implicitly; zero under RK4; ``w`` is drawn once per substep, held over the RK4
stages). :func:`safe_joints.calibrate_wbar` should recommend a ``wbar`` in ``[w_true, 2 w_true]``.

Part 2 (mismatch): ``SafeJoints/ArmReach-v0`` whose true link masses and joint damping are off by
the factor ``1 ± mismatch`` (:class:`envs.ModelMismatchWrapper`: the wrapper reads the nominal
model). ``wbar`` is calibrated with random probing; then ``steps`` env steps of a random and an
adversarial policy (full acceleration toward a limit chosen at random per joint, re-chosen every
25 steps, as in ``train.safety_sweep``) run with ``wbar = 0`` and with the calibrated ``wbar``
(``--probe adversarial``: calibrated with the adversarial policy; ``--ddq-max``: other limits);
the independent :class:`envs.SubstepViolationMonitor` counts the violating substeps. For
comparison the largest ``|w|`` of a calibration probed by the other policy is printed too.

Usage::

Part 1 prints its expectation as ``target: <env> recommended / w_true, min over joints >= 1.00`` and
``... max over joints <= 2.00`` with the measured value and the verdict.

    python -m benchmarks.safety.calibration_check                      # 100,000 steps per run
    python -m benchmarks.safety.calibration_check --steps 5000 --cal-steps 2000   # a quick look
    python -m benchmarks.safety.calibration_check --skip-injected --probe adversarial --ddq-max 16 2 30 30 30 30 30
    python -m benchmarks.safety.calibration_check --out runs/bench    # + runs/bench/calibration_check.json
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np

import envs
from benchmarks import harness
from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop, calibrate_wbar, select_joints

SCRIPT = "benchmarks.safety.calibration_check"
ENVS = {"SafeJoints/ArmReach-v0": {}, "Reacher-v5": {"dq_max": 5.0}}
W_FRACTION = 0.2  # w_true = 0.2 * ddq_max (ArmReach) ...
REACHER_W = 5.0  # ... and 5 rad/s² on Reacher-v5 (its ddq_max is estimated)


class UniformForce(SubstepHook):
    """Adds ``(M + h D) w``, ``w ~ U[-w_true, w_true]`` per controlled dof, drawn per substep."""

    def __init__(self, env: gym.Env, w_true: np.ndarray, seed: int) -> None:
        self.loop = SubstepLoop.attach(env)
        model = self.loop.model
        self.dofs = np.asarray(select_joints(model).dof_adr)
        self.w_true, self.rng = w_true, np.random.default_rng(seed)
        self.w, self.added, self.force = np.zeros(model.nv), np.zeros(model.nv), np.zeros(model.nv)
        euler_damping = self.loop.integrator == "Euler" and not model.opt.disableflags & (
            int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP) | int(mujoco.mjtDisableBit.mjDSBL_DAMPER))
        self.implicit = model.opt.timestep * model.dof_damping if euler_damping else np.zeros(model.nv)
        self.time = np.inf
        self.loop.add(self)

    def begin_substep(self, model, data, substep):
        if data.time < self.time:  # the env was reset, which zeroed qfrc_applied
            self.added[:] = 0.0
        self.time = data.time
        self.w[self.dofs] = self.rng.uniform(-self.w_true, self.w_true)

    def apply(self, model, data):
        data.qfrc_applied -= self.added
        mujoco.mj_mulM(model, data, self.force, self.w)
        self.added[:] = self.force + self.implicit * self.w
        data.qfrc_applied += self.added


def injected(env_id: str, steps: int, seed: int, report: harness.Report | None = None) -> list[str]:
    env = gym.make(env_id)
    kwargs = ENVS[env_id]
    limits = getattr(env.unwrapped, "joint_limits", None)
    w_true = W_FRACTION * np.asarray(limits.ddq_max) if limits is not None else np.full(2, REACHER_W)
    UniformForce(env, w_true, seed + 1)
    t0 = time.perf_counter()
    cal = calibrate_wbar(env, steps=steps, seed=seed, **kwargs)
    ratio = cal.recommended_wbar / w_true
    lines = [f"{env_id} ({cal.integrator}), injected w_true = {np.round(w_true, 4).tolist()} rad/s², "
             f"{steps} steps ({time.perf_counter() - t0:.0f} s)", cal.table(),
             f"recommended / w_true = {np.round(ratio, 4).tolist()}  "
             f"(in [1, 2] on every joint: {bool(np.all((ratio >= 1) & (ratio <= 2)))})"]
    print("\n".join(lines), flush=True)
    if report is not None:
        report.figure(f"{env_id} recommended / w_true", ratio, "per joint")
        report.target(f"{env_id} recommended / w_true, min over joints", float(ratio.min()), ">=", 1.0)
        report.target(f"{env_id} recommended / w_true, max over joints", float(ratio.max()), "<=", 2.0)
    return lines


def _policy_actions(policy: str, rng: np.random.Generator, n: int):
    target = rng.choice([-1.0, 1.0], n)
    k = 0
    while True:
        if policy == "random":
            yield rng.uniform(-1.0, 1.0, n).astype(np.float32)
        else:
            if k % 25 == 0:
                target = rng.choice([-1.0, 1.0], n)
            yield target.astype(np.float32)
        k += 1


def mismatch_env(scale: float) -> gym.Env:
    return envs.ModelMismatchWrapper(gym.make("SafeJoints/ArmReach-v0"), mass_scale=scale, damping_scale=scale)


def violations(scale: float, wbar: np.ndarray, policy: str, steps: int, seed: int, **wrapper_kwargs) -> dict:
    env = SafeJointsWrapper(mismatch_env(scale), wbar=wbar, **wrapper_kwargs)
    limits = env.joint_limits
    monitor = envs.SubstepViolationMonitor(env, dq_max=limits.dq_max)
    rng = np.random.default_rng(seed)
    monitor.reset(seed=seed)
    saturated = 0
    actions = _policy_actions(policy, rng, env.action_space.shape[0])
    for _ in range(steps):
        _, _, terminated, truncated, info = monitor.step(next(actions))
        saturated += bool(info["saturated"])
        if terminated or truncated:
            monitor.reset()
    summary = monitor.summary()
    monitor.close()
    return {"violating": int(summary["violating_substeps"]), "substeps": int(summary["substeps"]),
            "pos": float(summary["max_position_overshoot"]), "vel": float(summary["max_velocity_overshoot"]),
            "saturated": saturated}


def _probe_policy(name: str, seed: int):
    if name == "random":
        return None  # calibrate_wbar's own uniform random actions
    actions = _policy_actions(name, np.random.default_rng(seed + 3), 7)
    return lambda obs: next(actions)


def mismatch(scale: float, cal_steps: int, steps: int, seed: int, skip_violations: bool = False,
             probe: str = "random", report: harness.Report | None = None, **wrapper_kwargs) -> list[str]:
    t0 = time.perf_counter()
    cal = calibrate_wbar(mismatch_env(scale), steps=cal_steps, seed=seed, policy=_probe_policy(probe, seed),
                         **wrapper_kwargs)
    lines = [f"ArmReach-v0, true link masses and damping x {scale:g} (nominal model read by the wrapper), "
             f"{wrapper_kwargs or 'nominal limits'}, calibrated with {cal_steps} {probe} steps "
             f"({time.perf_counter() - t0:.0f} s)", cal.table()]
    lines += cal.problems()
    other = "adversarial" if probe == "random" else "random"
    alt = calibrate_wbar(mismatch_env(scale), steps=cal_steps, seed=seed, policy=_probe_policy(other, seed),
                         **wrapper_kwargs)
    lines.append(f"max |w| with {other} probing instead: {np.round(alt.max_abs_w, 3).tolist()} "
                 f"(x {np.round(alt.max_abs_w / cal.max_abs_w, 3).tolist()} of the {probe} probe's)")
    if skip_violations:
        return lines
    wbar = np.minimum(cal.recommended_wbar, cal.max_wbar)
    if not cal.all_admissible:
        lines.append("(not admissible: running with wbar capped at max_wbar)")
    head = f"{'policy':<12}{'wbar':<12}{'steps':>8}{'violating substeps':>20}{'max pos. over':>15}" \
           f"{'max vel. over':>15}{'saturated steps':>17}"
    lines.append(head)
    for policy in ("random", "adversarial"):
        for name, w in (("0", np.zeros_like(wbar)), ("calibrated", wbar)):
            t1 = time.perf_counter()
            r = violations(scale, w, policy, steps, seed + 7, **wrapper_kwargs)
            if report is not None:
                report.data.setdefault("violations", []).append({"scale": scale, "policy": policy, "wbar": name,
                                                                 "steps": steps, **r})
            lines.append(f"{policy:<12}{name:<12}{steps:>8}{r['violating']:>20}{r['pos']:>15.3g}{r['vel']:>15.3g}"
                         f"{r['saturated']:>17}   ({time.perf_counter() - t1:.0f} s)")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=100_000, help="env steps per violation run (default: %(default)s)")
    p.add_argument("--cal-steps", type=int, default=10_000, help="calibration steps (default: %(default)s)")
    p.add_argument("--mismatch", type=float, nargs="*", default=[0.2],
                   help="relative mass and damping errors; each is run as 1+x and 1-x (default: 0.2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--skip-injected", action="store_true", help="only the model-mismatch part")
    p.add_argument("--skip-violations", action="store_true", help="calibrations only, no violation runs")
    p.add_argument("--probe", choices=("random", "adversarial"), default="random",
                   help="policy of the calibration (default: random)")
    p.add_argument("--ddq-max", type=float, nargs=7, metavar="DDQ",
                   help="ArmReach ddq_max per joint, rad/s² (default: the env's)")
    harness.add_out_argument(p)
    args = p.parse_args(argv)
    report = harness.Report(SCRIPT, argv)
    if not args.skip_injected:
        for env_id in ENVS:
            injected(env_id, args.cal_steps, args.seed, report)
            print(flush=True)
    for x in args.mismatch:
        for scale in (1.0 + x, 1.0 - x):
            extra = {} if args.ddq_max is None else {"ddq_max": np.array(args.ddq_max)}
            lines = mismatch(scale, args.cal_steps, args.steps, args.seed, args.skip_violations, args.probe, report,
                             **extra)
            print("\n".join(lines), "\n", flush=True)
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
