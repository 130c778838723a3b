"""An independent per-substep recorder and disturbance installed with ``mujoco.set_mjcb_control``.

It shares nothing with ``safe_joints`` or ``envs``: MuJoCo calls it (as it would call any user's
control callback) at every stage of every substep, before the wrapper's controller computes its
controls. For each recorded env it

* counts its calls (``frame_skip`` per step under Euler/implicitfast, ``4 frame_skip`` under RK4);
* at the first call of each substep (every call under Euler/implicitfast; every fourth under RK4,
  whose stage times ``t, t+h/2, t+h/2, t+h`` make the fourth stage's time equal to the next
  substep's start, so calls are counted, and the start times are checked to advance by ``h``)
  checks the state there, the end state of the previous substep, against the nominal limits
  (``jnt_range``, ``|dq| <= dq_max``), and draws one disturbance ``w`` (``|w_j| <= wbar_j``:
  uniform, or ``wbar * sign(dq)``: toward the limit the joint moves to);
* at every call adds to ``qfrc_applied`` the force ``(M(q) + diag(h d)) w`` of the current stage
  state (``h d``: the damping Euler/implicitfast treat implicitly, under implicitfast with the joint
  servos' ``kv``; 0 under RK4), replacing its
  previous contribution, so the joints' accelerations change by exactly ``w`` at every stage.

``--contacts-off`` adds, for the envs it names (default Pusher-v5), a run of the same env with MuJoCo's
contacts disabled (``mjDSBL_CONTACT`` set before wrapping): Pusher-v5's arm can press on the table
harder than its +-2 N m motors can resist, a force outside the ``|w| <= wbar`` the guarantee assumes,
and the extra row shows the guarantee itself with that force taken away.

After the table, a line per run with a violation describes its first one: the joint, its velocity
at the ends of the substep in which it left the limits, and the constraint torques (contacts, joint
limits) MuJoCo applied in that substep, beside the most torque the motors can give.

Script: the must-show numbers (robust wrapper, ``wbar`` = ``--frac`` x ``max_wbar``, the wrapper
settings of ``train/configs/<env>.yaml``; a policy alternating random and full-acceleration pushes
toward a limit); the targets, ``target: recorded violations == 0`` and ``target: steps with another
call count == 0`` (each with its measured value and verdict), set the exit status (1 if one is missed)::

    python -m benchmarks.safety.callback_recorder --steps 20000
    python -m benchmarks.safety.callback_recorder --steps 2000 --out runs/bench   # + runs/bench/callback_recorder.json
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time
import warnings

import mujoco
import numpy as np

from benchmarks import harness

SCRIPT = "benchmarks.safety.callback_recorder"

ENVS = ("Reacher-v5", "Pusher-v5", "SafeJoints/SingleJoint-v0")
_TOL = 1e-9  # rad, rad/s


class Recorder:
    """The recorder of one env (``env.unwrapped``): ``dofs``/``qadr`` of the recorded hinge/slide
    joints, ``dq_max`` and ``wbar`` ``(n,)``, ``mode`` ``"uniform"`` or ``"toward"``."""

    def __init__(self, unwrapped, joints, dq_max, wbar, mode="uniform", seed=0):
        m = unwrapped.model
        self.model, self.data, self.env = m, unwrapped.data, unwrapped
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) for name in joints]
        self.dofs = np.array([m.jnt_dofadr[j] for j in ids])
        self.qadr = np.array([m.jnt_qposadr[j] for j in ids])
        limited = np.array([bool(m.jnt_limited[j]) for j in ids])
        self.lo = np.where(limited, [m.jnt_range[j][0] for j in ids], -np.inf)
        self.hi = np.where(limited, [m.jnt_range[j][1] for j in ids], np.inf)
        self.dq_max = np.broadcast_to(np.asarray(dq_max, float), self.dofs.shape).copy()
        self.wbar = np.broadcast_to(np.asarray(wbar, float), self.dofs.shape).copy()
        self.mode = mode
        self.rng = np.random.default_rng(seed)
        rk4 = m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        self.stages = 4 if rk4 else 1
        damper_off = m.opt.disableflags & (mujoco.mjtDisableBit.mjDSBL_DAMPER | mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        self.implicit = np.zeros(m.nv) if rk4 or damper_off else m.opt.timestep * m.dof_damping
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST:
            # implicitfast also integrates the velocity term of a joint actuator's affine bias implicitly
            # (a servo's kv: -gear^2 biasprm[2] per unit velocity), so the force that changes the joints'
            # accelerations by w carries it too (MuJoCo drops it while forcerange clamps that actuator)
            for a in range(m.nu):
                if (m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                        and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE):
                    dof = m.jnt_dofadr[m.actuator_trnid[a, 0]]
                    self.implicit[dof] -= m.opt.timestep * m.actuator_gear[a, 0] ** 2 * m.actuator_biasprm[a, 2]
        self.w = np.zeros(m.nv)
        self.force = np.zeros(m.nv)
        self.added = np.zeros(m.nv)
        self.calls = self.substeps = self.violations = self.violating_substeps = 0
        self.max_w = 0.0
        self._start_time = None
        self.time_errors = 0
        self.active = False  # set around env.step: reset's mj_forward also calls mjcb_control
        self.outside_calls = 0
        self.prev_dq = np.zeros(self.dofs.shape)  # the controlled joints' velocities at the previous substep end
        self.first_violation: dict | None = None  # where the first violation happened (see check_state)

    def episode_start(self):
        """Call after every ``env.reset`` (MuJoCo zeroed ``qfrc_applied``)."""
        self.added[:] = 0.0
        self._start_time = None
        self.prev_dq[:] = self.data.qvel[self.dofs]  # (the reset state: the first substep starts there)

    def check_state(self):
        """Count violations of the current state (substep ends, and the last one of a run)."""
        q, dq = self.data.qpos[self.qadr], self.data.qvel[self.dofs]
        bad = (q > self.hi + _TOL) | (q < self.lo - _TOL) | (np.abs(dq) > self.dq_max + _TOL)
        self.violations += int(bad.sum())
        self.violating_substeps += int(bad.any())
        if bad.any() and self.first_violation is None:
            j = int(np.flatnonzero(bad)[0])
            # qfrc_constraint is still the one of the substep that just ended (Euler/implicitfast: the next
            # mj_step2 replaces it; under RK4 it is the last stage's)
            self.first_violation = dict(substep=self.substeps, joint=j, dq_before=float(self.prev_dq[j]),
                                        dq_after=float(dq[j]), constraint=self.data.qfrc_constraint[self.dofs].copy())
        self.prev_dq[:] = dq

    def __call__(self, m, d):
        d = self.data
        if not self.active:
            self.outside_calls += 1
            return
        if self.calls % self.stages == 0:  # a substep starts
            if self._start_time is not None and abs(d.time - self._start_time - m.opt.timestep) > 1e-9:
                self.time_errors += 1
            self._start_time = d.time
            if self.substeps:
                self.check_state()
            self.substeps += 1
            dq = d.qvel[self.dofs]
            if self.mode == "uniform":
                w = self.rng.uniform(-1.0, 1.0, self.dofs.shape) * self.wbar
            else:
                w = np.where(dq >= 0, 1.0, -1.0) * self.wbar
            self.w[:] = 0.0
            self.w[self.dofs] = w
            self.max_w = max(self.max_w, float(np.max(np.abs(w) / np.maximum(self.wbar, 1e-300))))
        self.calls += 1
        mujoco.mj_mulM(m, d, self.force, self.w)
        self.force += self.implicit * self.w
        d.qfrc_applied += self.force - self.added
        self.added[:] = self.force


class Recorders:
    """The one process-wide callback: routes MuJoCo's calls to the :class:`Recorder` of their ``MjData``."""

    def __init__(self):
        self.by_data: dict[int, Recorder] = {}
        self.other_calls = 0

    def add(self, recorder: Recorder) -> Recorder:
        self.by_data[id(recorder.data)] = recorder
        return recorder

    def __call__(self, m, d):
        recorder = self.by_data.get(id(d))
        if recorder is None:
            self.other_calls += 1
        else:
            recorder(m, d)

    def install(self, as_c_function: bool = False):
        """Install as ``mujoco.set_mjcb_control``'s callback: the Python callable itself, or (``as_c_function``)
        wrapped in a ctypes C function, which MuJoCo calls like any C callback."""
        if not as_c_function:
            mujoco.set_mjcb_control(self)
            return
        by_address = {recorder.data._address: recorder for recorder in self.by_data.values()}

        def call(mp, dp):
            recorder = by_address.get(dp)
            if recorder is None:
                self.other_calls += 1
            else:
                recorder(recorder.model, recorder.data)

        self._c_function = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(call)  # kept referenced
        mujoco.set_mjcb_control(self._c_function)


def _config_wrapper(env_id):
    from train.config import load_config

    return dict(load_config(env_id).wrapper)


def _made(env_id: str, contacts: bool):
    import gymnasium as gym

    import envs  # noqa: F401 - registers SafeJoints/*

    env = gym.make(env_id)
    if not contacts:  # before wrapping: the wrapper reads the disable flags when it is built
        env.unwrapped.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return env


def make_env(env_id: str, frac: float, recorders: Recorders, seed: int = 0, contacts: bool = True):
    """The robust wrapper on ``env_id`` (``contacts`` False: MuJoCo's contacts disabled) with its recorder
    (build every env before :meth:`Recorders.install`: MuJoCo's model compiler runs ``mjcb_control`` on an
    internal ``mjData`` that a Python callback cannot be handed, and the bindings then raise)."""
    from safe_joints import SafeJointsWrapper, max_wbar

    kwargs = _config_wrapper(env_id)
    env = _made(env_id, contacts)
    probe = SafeJointsWrapper(_made(env_id, contacts), **kwargs)
    wbar = frac * max_wbar(probe.bound_limits, probe.dt)
    env = SafeJointsWrapper(env, method="robust", wbar=wbar, **kwargs)
    rec = recorders.add(Recorder(env.unwrapped, env.selection.names, env.joint_limits.dq_max, wbar,
                                 mode="toward" if seed % 2 else "uniform", seed=seed))
    return env, rec


def run_env(env, rec: Recorder, steps: int, seed: int = 0) -> dict:
    """``steps`` steps under the recorder's disturbance; its counts."""
    rng = np.random.default_rng(seed)
    n = env.action_space.shape[0]
    env.reset(seed=seed)
    rec.episode_start()
    target = rng.choice([-1.0, 1.0], n)
    saturated = wrapper_violations = bad_counts = near_saturation = 0
    last_saturated = -(10**9)
    start = time.perf_counter()
    for k in range(steps):
        before = rec.calls
        violations_before = rec.violations
        if k % 25 == 0:
            target = rng.choice([-1.0, 1.0], n)
        action = target if (k // 200) % 2 else rng.uniform(-1.0, 1.0, n)
        rec.active = True
        try:
            _, _, terminated, truncated, info = env.step(action.astype(np.float32))
        finally:
            rec.active = False
        bad_counts += rec.calls - before != env.unwrapped.frame_skip * rec.stages
        saturated += bool(info["saturated"])
        last_saturated = k if info["saturated"] else last_saturated
        wrapper_violations += info["violations"]
        if k - last_saturated <= 10:  # counted at the next substep start: this step's end states
            near_saturation += rec.violations - violations_before
        if terminated or truncated:
            rec.check_state()
            env.reset()
            rec.episode_start()
    rec.check_state()
    seconds = time.perf_counter() - start
    return {"env": env.spec.id if env.spec else "", "steps": steps, "calls": rec.calls,
            "calls_per_step": rec.calls / steps, "expected_per_step": env.unwrapped.frame_skip * rec.stages,
            "steps_with_other_count": bad_counts, "substeps": rec.substeps, "violations": rec.violations,
            "violating_substeps": rec.violating_substeps, "saturated_steps": saturated,
            "violations_within_10_steps_of_saturation": near_saturation,
            "wrapper_violations": wrapper_violations, "time_errors": rec.time_errors, "max_w_over_wbar": rec.max_w,
            "mode": rec.mode, "seconds": seconds, "first_violation": rec.first_violation}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--frac", type=float, default=0.5, help="wbar as a fraction of max_wbar (default 0.5)")
    parser.add_argument("--envs", default=",".join(ENVS))
    parser.add_argument("--seeds", default="0,1", help="even seeds: uniform w, odd: w toward the limit")
    parser.add_argument("--contacts-off", default=None,
                        help="envs of --envs (comma-separated; '' for none) also run with contacts disabled "
                             "(default: Pusher-v5 when it is in --envs)")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")
    env_ids = args.envs.split(",")
    if args.contacts_off is None:
        no_contact = [e for e in env_ids if e == "Pusher-v5"]
    else:
        no_contact = [e for e in args.contacts_off.split(",") if e]
    unknown = sorted(set(no_contact) - set(env_ids))
    if unknown:
        parser.error(f"--contacts-off must name envs of --envs {env_ids}. Got: {unknown}")
    seeds = [int(s) for s in args.seeds.split(",")]
    recorders = Recorders()
    variants = [(env_id, True) for env_id in env_ids] + [(env_id, False) for env_id in no_contact]
    runs = [(env_id + ("" if contacts else " (no contact)"), seed,
             *make_env(env_id, args.frac, recorders, seed, contacts))
            for env_id, contacts in variants for seed in seeds]
    report = harness.Report(SCRIPT, argv)
    print(f"# robust wrapper, wbar = {args.frac} x max_wbar, train/configs wrapper settings; the recorder is "
          f"mujoco.set_mjcb_control's callback, injects |w| <= wbar and counts violations per substep")
    print(f"{'env':<28} {'w':<8} {'steps':>7} {'calls/step':>10} {'expect':>6} {'viol':>5} {'viol_sub':>8} "
          f"{'saturated':>9} {'viol_sat':>8} {'wrap_viol':>9} {'time_err':>8} {'s':>6}")
    print("# viol: joint x substep violations the recorder saw; viol_sat: those within 10 steps after a step whose "
          "controls saturated; wrap_viol: the wrapper's own count")
    recorders.install()
    firsts, results = [], []
    try:
        for env_id, seed, env, rec in runs:
            r = run_env(env, rec, args.steps, seed)
            if r["first_violation"] is not None:
                firsts.append((env_id, r["mode"], env, r["first_violation"]))
            results.append({"run": env_id, "seed": seed, **{k: v for k, v in r.items() if k != "first_violation"}})
            print(f"{env_id:<28} {r['mode']:<8} {r['steps']:>7} {r['calls_per_step']:>10.2f} "
                  f"{r['expected_per_step']:>6} {r['violations']:>5} {r['violating_substeps']:>8} "
                  f"{r['saturated_steps']:>9} {r['violations_within_10_steps_of_saturation']:>8} "
                  f"{r['wrapper_violations']:>9} {r['time_errors']:>8} "
                  f"{r['seconds']:>6.1f}", flush=True)
    finally:
        mujoco.set_mjcb_control(None)
    for env_id, mode, env, first in firsts:
        names, m = env.selection.names, env.unwrapped.model
        acts = env.selection.actuator_ids
        reach = np.abs(m.actuator_ctrlrange[acts] * m.actuator_gear[acts, :1]).max()  # (motors: gear x control)
        j = first["joint"]
        forces = ", ".join(f"{name} {f:+.2f}" for name, f in zip(names, first["constraint"]) if abs(f) > 0.005)
        print(f"# first violation, {env_id} {mode}: substep {first['substep']}, {names[j]} velocity "
              f"{first['dq_before']:+.3f} -> {first['dq_after']:+.3f} rad/s within that substep; its constraint "
              f"torques (N m): {forces or 'none'}; the motors reach {reach:g} N m at most")
    report.table("runs", list(results[0]) if results else [], [list(r.values()) for r in results], printed=False)
    report.target("recorded violations", sum(r["violations"] for r in results), "==", 0, fmt="d")
    report.target("steps with another call count", sum(r["steps_with_other_count"] for r in results), "==", 0,
                  fmt="d")
    return report.finish(args.out, check=True)


if __name__ == "__main__":
    sys.exit(main())
