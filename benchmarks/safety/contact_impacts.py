"""Impacts under the independent recorder: where the motors cannot cancel a contact, is it counted?

For each env, disturbance mode and policy, the robust wrapper (the env's ``train/configs`` settings, or
``--margins none``) runs under :mod:`benchmarks.safety.callback_recorder`'s ``mjcb_control`` recorder,
which injects its own ``|w| <= wbar`` (uniform, or toward the limit the joint moves to) and counts the
substeps outside the nominal limits. Its subclass here also checks, at every substep, what the wrapper
promises and what it reports:

* **realised**: the controlled joints' acceleration over the substep, ``(dq' - dq) / h``, minus the
  recorder's own ``w``, against the step's command ``info["acceleration"]`` (Euler: exact, up to
  rounding, unless a control saturated or the inverse dynamics missed a force); a substep where it
  differs by more than ``REALISED_TOL`` is *missed*: a force the motors did not cancel;
* **outside wbar**: a substep where ``(dq' - dq) / h`` itself left ``[a - wbar, a + wbar]`` (the missed
  force and the recorder's ``w`` together exceed what the bounds allow for): the premise of the
  guarantee failed. Per step, the recorder's count against the wrapper's ``info["unrealised_substeps"]``:
  a step where the wrapper counted fewer is **unflagged** (the target is none); its
  ``info["saturated_substeps"]`` is shown beside.

Every violating substep is traced: the joint, its overshoot, and how many substeps before it the
last substep outside wbar was.

The policies are those of ``safe-joints sweep`` (:mod:`train.safety_sweep`): ``impact``
(:class:`train.policies.ImpactSeekingPolicy`), ``adversarial`` (full acceleration toward a random
corner, re-drawn every 25 steps) and ``random``. The targets, ``unflagged steps == 0`` and
``unexplained violating steps == 0`` (:class:`train.policies.ViolationCauses`: a violation with no
substep outside ``wbar`` since the state was last in the kernel), set the exit status::

    python -m benchmarks.safety.contact_impacts --steps 20000
    python -m benchmarks.safety.contact_impacts --envs SafeJoints/BoxWall-v0 --policies impact --margins none
"""

from __future__ import annotations

import argparse
import bisect
import sys
import time
import warnings

import mujoco
import numpy as np

from benchmarks import harness
from benchmarks.safety.callback_recorder import Recorder, Recorders

SCRIPT = "benchmarks.safety.contact_impacts"
ENVS = ("SafeJoints/BoxWall-v0", "SafeJoints/DoubleImpact-v0", "Pusher-v5")
POLICIES = ("impact", "adversarial")
MODES = ("uniform", "toward")
REALISED_TOL = 1e-6  # rad/s²: Euler realises the command to ~1e-12 (tests/test_wrapper_dynamics.py)


class RealisationRecorder(Recorder):
    """:class:`~benchmarks.safety.callback_recorder.Recorder` that also logs, at every substep start, the
    controlled joints' velocity and the ``w`` it draws, and traces every violating substep."""

    def __init__(self, unwrapped, joints, dq_max, wbar, mode="uniform", seed=0):
        super().__init__(unwrapped, joints, dq_max, wbar, mode=mode, seed=seed)
        self.log: list[tuple[np.ndarray, np.ndarray]] = []
        self.traces: list[dict] = []
        self.unrealised: list[int] = []  # the substeps outside wbar, counted from 1 like ``substeps``
        self.entering: list[np.ndarray] = []  # |dq| at the start of each of them, rad/s

    def check_state(self):
        before = self.violating_substeps
        q, dq = self.data.qpos[self.qadr], self.data.qvel[self.dofs]
        super().check_state()
        if self.violating_substeps > before:
            position = np.maximum(q - self.hi, self.lo - q)
            velocity = np.abs(dq) - self.dq_max
            j = int(np.argmax(np.maximum(position, velocity)))
            kind = "position" if position[j] >= velocity[j] else "velocity"
            self.traces.append(dict(substep=self.substeps, joint=j, kind=kind,
                                    over=float(max(position[j], velocity[j])), dq=float(dq[j])))

    def __call__(self, m, d):
        if self.active and self.calls % self.stages == 0:
            self.log.append((self.data.qvel[self.dofs], None))
        super().__call__(m, d)
        if self.log and self.log[-1][1] is None:
            self.log[-1] = (self.log[-1][0], self.w[self.dofs].copy())

    def finish_step(self, acceleration: np.ndarray) -> tuple[int, int, float]:
        """After a step with command ``acceleration`` (rad/s², ``(n,)``): ``(substeps outside wbar, missed
        substeps, largest missed force in rad/s²)``; the log starts anew."""
        h = self.model.opt.timestep
        ends = [entry[0] for entry in self.log[1:]] + [self.data.qvel[self.dofs]]
        first = self.substeps - len(self.log)
        outside = missed = 0
        worst = 0.0
        for k, ((dq, w), end) in enumerate(zip(self.log, ends)):
            realised = (end - dq) / h
            error = float(np.max(np.abs(realised - w - acceleration)))
            worst = max(worst, error)
            missed += error > REALISED_TOL
            if np.any(np.abs(realised - acceleration) > self.wbar + REALISED_TOL):
                outside += 1
                self.unrealised.append(first + k + 1)
                self.entering.append(np.abs(dq))
        self.log.clear()
        return outside, missed, worst

    def since_unrealised(self, substep: int) -> tuple[int | None, np.ndarray | None]:
        """Substeps from the last substep outside wbar at or before ``substep`` to it, and the joints' ``|dq|``
        at its start (None, None: none before)."""
        i = bisect.bisect_right(self.unrealised, substep)
        return (None, None) if i == 0 else (substep - self.unrealised[i - 1], self.entering[i - 1])


def classify(trace: dict, bound: np.ndarray) -> str:
    """What a violating substep followed: ``pressed`` (a position violation in a substep outside wbar: a
    contact pushing the joint past its range), ``second impact`` (the joint entered the last substep outside
    wbar faster than its bound ``bound``, rad/s: still braking from an earlier impact), ``single impact``
    (it entered within its bound: the margins were too small for that one), ``none`` (no such substep)."""
    if trace["entering"] is None:
        return "none"
    if trace["kind"] == "position" and trace["since_unrealised"] == 0:
        return "pressed"
    j = trace["joint"]
    return "second impact" if trace["entering"][j] > bound[j] * (1 + 1e-9) else "single impact"


def make_env(env_id: str, frac: float, recorders: Recorders, mode: str, seed: int, margins: bool):
    """The robust wrapper (``wbar = frac max_wbar`` of its bound limits, ``train/configs`` settings unless
    ``margins`` is False) on ``env_id``, with its :class:`RealisationRecorder`."""
    import gymnasium as gym

    import envs  # noqa: F401 - registers SafeJoints/*
    from safe_joints import SafeJointsWrapper, max_wbar
    from train.config import load_config

    kwargs = dict(load_config(env_id).wrapper)
    if not margins:
        kwargs = {k: v for k, v in kwargs.items() if k not in ("position_margin", "velocity_margin")}
    probe = SafeJointsWrapper(gym.make(env_id), **kwargs)
    wbar = frac * max_wbar(probe.bound_limits, probe.dt)
    env = SafeJointsWrapper(gym.make(env_id), method="robust", wbar=wbar, **kwargs)
    rec = recorders.add(RealisationRecorder(env.unwrapped, env.selection.names, env.joint_limits.dq_max, wbar,
                                            mode=mode, seed=seed))
    return env, rec


def run(env, rec: RealisationRecorder, policy: str, steps: int, seed: int) -> dict:
    from train.policies import ContactTracker, ImpactSeekingPolicy, ViolationCauses

    rng = np.random.default_rng(seed)
    n = env.action_space.shape[0]
    env.reset(seed=seed)
    rec.episode_start()
    contacts = ContactTracker(env, env.bound_limits.dq_max)
    slams = ImpactSeekingPolicy(contacts, n, rng)
    target = rng.choice([-1.0, 1.0], n)
    saturated = reported = outside = missed = unflagged = over_reported = 0
    worst = 0.0
    firsts, steps_info = [], []  # per step: its first substep (counted from 1), its info
    start = time.perf_counter()
    for k in range(steps):
        if policy == "impact":
            action = slams()
        elif policy == "random":
            action = rng.uniform(-1.0, 1.0, n)
        else:
            if k % 25 == 0:
                target = rng.choice([-1.0, 1.0], n)
            action = target
        firsts.append(rec.substeps + 1)
        rec.active = True
        try:
            _, _, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        finally:
            rec.active = False
        contacts.update()
        out, miss, error = rec.finish_step(info["acceleration"])
        saturated += info["saturated_substeps"]
        reported += info["unrealised_substeps"]
        outside += out
        missed += miss
        unflagged += out > info["unrealised_substeps"]
        over_reported += out < info["unrealised_substeps"]
        worst = max(worst, error)
        steps_info.append((info, terminated or truncated))
        if terminated or truncated:
            rec.check_state()
            env.reset()
            rec.episode_start()
            contacts.reset()
    rec.check_state()
    traces = rec.traces
    violating = np.zeros(len(firsts), np.int64)  # per step, from the recorder's traces
    kinds = dict.fromkeys(("pressed", "second impact", "single impact", "none"), 0)
    joints = dict.fromkeys(env.selection.names, 0)  # violating substeps per joint (the joint most over)
    for t in traces:
        t["since_unrealised"], t["entering"] = rec.since_unrealised(t["substep"])
        t["cause"] = classify(t, env.bound_limits.dq_max)
        kinds[t["cause"]] += 1
        joints[env.selection.names[t["joint"]]] += 1
        t["entering"] = None if t["entering"] is None else t["entering"].tolist()
        t["step"] = bisect.bisect_right(firsts, t["substep"]) - 1
        violating[t["step"]] += 1
    causes = ViolationCauses()
    for k, (info, ended) in enumerate(steps_info):
        if causes.update(info, int(violating[k])):
            print(f"# unexplained violation at step {k} ({env.spec.id}, {rec.mode}, {policy})")
        if ended:
            causes.reset()
    return {"env": env.spec.id, "mode": rec.mode, "policy": policy, "steps": steps,
            "violating_substeps": rec.violating_substeps,
            "max_position_over": max((t["over"] for t in traces if t["kind"] == "position"), default=0.0),
            "max_velocity_over": max((t["over"] for t in traces if t["kind"] == "velocity"), default=0.0),
            "saturated_substeps": saturated, "unrealised_substeps": reported, "outside_wbar_substeps": outside,
            "missed_substeps": missed, "largest_missed": worst, "unflagged_steps": unflagged,
            "over_reported_steps": over_reported, "unexplained_steps": causes.unexplained, "impacts": contacts.onsets,
            "impacts_at_speed": sum(s >= 0.9 for s in contacts.speeds),
            "violations_within_10": sum(t["since_unrealised"] is not None and t["since_unrealised"] <= 10
                                        for t in traces),
            "latest_violation": max((10**9 if t["since_unrealised"] is None else t["since_unrealised"] for t in traces),
                                    default=0),
            "after": kinds, "by_joint": joints, "seconds": time.perf_counter() - start, "traces": traces}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--frac", type=float, default=0.5, help="wbar as a fraction of max_wbar (default 0.5)")
    parser.add_argument("--envs", default=",".join(ENVS))
    parser.add_argument("--policies", default=",".join(POLICIES), help="impact, adversarial, random")
    parser.add_argument("--modes", default=",".join(MODES), help="the recorder's disturbance: uniform, toward")
    parser.add_argument("--margins", choices=("config", "none"), default="config",
                        help="the configs' position/velocity margins, or none")
    parser.add_argument("--seed", type=int, default=0)
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")
    recorders = Recorders()
    cells = [(e, mode, p) for e in args.envs.split(",") for mode in args.modes.split(",")
             for p in args.policies.split(",")]
    runs = [(e, mode, p, *make_env(e, args.frac, recorders, mode, args.seed, args.margins == "config"))
            for e, mode, p in cells]
    report = harness.Report(SCRIPT, argv)
    print(f"# robust wrapper, wbar = {args.frac} x max_wbar, margins: {args.margins}; recorder: mjcb_control, its "
          "own |w| <= wbar. saturated, unrealised: the wrapper's info counts (substeps); outside: the recorder's "
          "substeps with the acceleration outside [a - wbar, a + wbar]; missed: with a force besides its w; "
          "unflagged / over_rep: steps where the wrapper counted fewer / more than outside; unexpl.: violating steps "
          "without a cause (train.policies.ViolationCauses); viol<=10: violating "
          "substeps within 10 after one outside wbar; latest: the most substeps after one (1e9: none before)")
    head = ("env", "w", "policy", "viol_sub", "pos_over", "vel_over", "saturated", "unrealised", "outside",
            "missed", "largest", "unflagged", "over_rep", "unexpl.", "impacts", "at_speed", "viol<=10", "latest", "s")
    print(" ".join(f"{h:>10}" for h in head))
    results = []
    recorders.install()
    try:
        for env_id, mode, policy, env, rec in runs:
            r = run(env, rec, policy, args.steps, args.seed)
            results.append(r)
            print(f"{env_id.split('/')[-1]:>10} {mode:>10} {policy:>10} {r['violating_substeps']:>10} "
                  f"{r['max_position_over']:>10.3g} {r['max_velocity_over']:>10.3g} {r['saturated_substeps']:>10} "
                  f"{r['unrealised_substeps']:>10} {r['outside_wbar_substeps']:>10} {r['missed_substeps']:>10} "
                  f"{r['largest_missed']:>10.3g} {r['unflagged_steps']:>10} {r['over_reported_steps']:>10} "
                  f"{r['unexplained_steps']:>10} "
                  f"{r['impacts']:>10} {r['impacts_at_speed']:>10} "
                  f"{r['violations_within_10']:>10} {r['latest_violation']:>10} {r['seconds']:>10.1f}", flush=True)
    finally:
        mujoco.set_mjcb_control(None)
    for r in results:
        if r["violating_substeps"]:
            print(f"# {r['env']} {r['mode']} {r['policy']}: violating substeps after " +
                  ", ".join(f"{k}: {v}" for k, v in r["after"].items()) + "; by joint " +
                  ", ".join(f"{k}: {v}" for k, v in r["by_joint"].items() if v))
    for r in results:
        for t in r["traces"][:5]:
            print(f"# {r['env']} {r['mode']} {r['policy']}: substep {t['substep']}, joint {t['joint']} {t['kind']} "
                  f"over by {t['over']:.3g} (dq {t['dq']:+.3f} rad/s), {t['since_unrealised']} substeps after the last "
                  f"substep outside wbar ({t['cause']})")
    keys = [k for k in results[0] if k != "traces"] if results else []
    report.table("runs", keys, [[r[k] for k in keys] for r in results], printed=False)
    report.target("unflagged steps", sum(r["unflagged_steps"] for r in results), "==", 0, fmt="d")
    report.target("unexplained violating steps", sum(r["unexplained_steps"] for r in results), "==", 0, fmt="d")
    return report.finish(args.out, check=True)


if __name__ == "__main__":
    sys.exit(main())
