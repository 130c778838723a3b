"""Which arm models build through ``SafeJoints/JointReach-v0``, at which limits, and do they hold them?

For each MJCF given (MuJoCo Menagerie's arms reduced to their dynamics, e.g. ``../shared/menagerie/``:
not project files, so nothing here reads them by default) the env is built at the datasheet velocity
limits (``DATASHEET``, from that folder's README; the iiwa's torque limits from KUKA's datasheet, as
``torque_limits=``, since its model has none). Where the actuators cannot hold them, the env's refusal
is printed and the env is built at :func:`safe_joints.suggest_limits`'s ``dq_max`` and ``ddq_max``
instead. An arm the env or the wrapper refuses either way is listed as refused.

Then, per arm, four cells of ``--steps`` random-policy steps each (uniform actions of the wrapper's
action space, resets at the env's time limit): ``SafeJointsWrapper`` (robust bounds, the arm joints
the env declares) in acceleration and native mode, each at ``wbar = 0`` and at ``wbar = --frac x
max_wbar`` of the wrapper's own (narrowed) limits. The violations are counted by the independent
``mjcb_control`` recorder of :mod:`benchmarks.safety.callback_recorder` (it checks the nominal limits,
``jnt_range`` and ``|dq| <= dq_max``, at every substep, and in the ``wbar > 0`` cells draws the
disturbance itself, uniform in ``|w| <= wbar``, applied as ``qfrc_applied``); the steps and substeps in
which an actuator could not give the torque the command needed (``info["saturated"]``,
``info["saturated_substeps"]``) are counted too, and apart those in a step where the arm touched
itself or something (a MuJoCo contact: a self-collision, which the joint limits do not prevent).
``--contacts-off`` names arms that are also run with MuJoCo's contacts disabled (``mjDSBL_CONTACT``,
set before wrapping): UR5e's collision capsules let its forearm meet its wrist, a force outside the
``|w| <= wbar`` the guarantee assumes, and those rows show the guarantee with it taken away. The
targets: 0 recorded violating substeps in every cell, 0 saturated steps at ``wbar = 0`` outside
contacts (the exit status is 1 if one is missed). ``--impact-margins`` names arms whose contacts-on cells
get margins derived from their own impacts (:func:`safe_joints.estimate_impact_margin` over ``--steps``
random-control steps: the per-joint ``velocity_margin`` and, at each cell's ``wbar``, the
``position_margin``), the way Pusher-v5's training config does for its table. ``--scale`` multiplies the
datasheet velocities, ``--reserve`` is :func:`safe_joints.suggest_limits`' share of each torque limit left
free; ``--tolerance`` sets MuJoCo's constraint solver tolerance (and 1,000 iterations)
before wrapping: where constraints act on the arm's trees at every substep (a gripper linkage's
equalities), the acceleration MuJoCo realises is the one the inverse dynamics asks for only up to that
tolerance. Each cell also reports the largest excess over the nominal limits the recorder saw::

    python -m benchmarks.safety.menagerie_arms --xml ../shared/menagerie/{panda,fr3,ur5e,iiwa14,xarm7,gen3}.xml
    python -m benchmarks.safety.menagerie_arms --xml ../shared/menagerie/ur5e.xml --impact-margins ur5e
    python -m benchmarks.safety.menagerie_arms --xml ../shared/menagerie/xarm7.xml --scale 0.1 --tolerance 1e-14
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401  (registers SafeJoints/JointReach-v0)
from benchmarks import harness
from benchmarks.safety.callback_recorder import Recorder, Recorders
from safe_joints import SafeJointsError, SafeJointsWrapper, estimate_impact_margin, max_wbar, suggest_limits

SCRIPT = "benchmarks.safety.menagerie_arms"

DATASHEET = {  # rad/s (velocity), N m (torque where the model has none)
    "panda": dict(dq_max=[2.175] * 4 + [2.61] * 3),
    "fr3": dict(dq_max=[2.62] * 4 + [5.26, 4.18, 5.26]),
    "ur5e": dict(dq_max=[3.14] * 6),
    "iiwa14": dict(dq_max=[1.48, 1.48, 1.75, 1.31, 2.27, 2.36, 2.36], torque_limits=[320, 320, 176, 176, 110, 40, 40]),
    "xarm7": dict(dq_max=[3.14] * 7),
    "gen3": dict(dq_max=[1.39] * 4 + [1.22] * 3),
}
HEADER = ["arm", "limits", "action", "wbar/max_wbar", "steps", "substeps", "violating substeps", "violations",
          "largest excess", "saturated steps", "saturated substeps", "saturated steps in contact", "steps in contact",
          "s"]


class ContactRecorder(Recorder):
    """The callback recorder, also noting whether a contact was active at some substep of the current step, and
    keeping the largest excess over the nominal limits it saw (rad or rad/s)."""

    contact = False
    worst = 0.0

    def __call__(self, m, d):
        if self.active and self.data.ncon:
            self.contact = True
        super().__call__(m, d)

    def check_state(self):
        q, dq = self.data.qpos[self.qadr], self.data.qvel[self.dofs]
        self.worst = max(self.worst, float(np.concatenate([q - self.hi, self.lo - q, np.abs(dq) - self.dq_max]).max()))
        super().check_state()


def _short(exc: Exception) -> str:
    text = str(exc)
    return text if len(text) < 400 else text[:400] + " ..."


def build(xml: Path, scale: float = 1.0, reserve: float = 0.25) -> tuple[dict, str] | None:
    """The ``gym.make`` keyword arguments at which ``xml`` builds (the datasheet ``dq_max`` times ``scale``), and
    which limits they are; None if refused."""
    name = xml.stem
    kwargs = dict(DATASHEET.get(name, {}))
    if "dq_max" not in kwargs:
        print(f"{name}: no datasheet entry, skipped")
        return None
    kwargs["dq_max"] = [scale * v for v in kwargs["dq_max"]]
    make = dict(xml_file=str(xml.resolve()), **kwargs)
    try:
        env = gym.make("SafeJoints/JointReach-v0", **make)
        print(f"{name}: builds at the datasheet dq_max {kwargs['dq_max']}")
        which = "datasheet"
    except SafeJointsError as exc:
        print(f"{name}: refused at the datasheet dq_max: {type(exc).__name__}: {_short(exc)}")
        try:
            probe = gym.make("SafeJoints/JointReach-v0", **dict(make, dq_max=0.01, ddq_max=1.0))
            suggested = suggest_limits(probe, kwargs["dq_max"], reserve=reserve)
            make["dq_max"], make["ddq_max"] = suggested.dq_max.tolist(), suggested.ddq_max.tolist()
            print(f"  suggest_limits: dq_max {suggested.dq_max.tolist()} ddq_max {suggested.ddq_max.round(3).tolist()} "
                  f"max_wbar {suggested.max_wbar.round(3).tolist()} reasons {list(suggested.reason)}")
            env = gym.make("SafeJoints/JointReach-v0", **make)
            which = "suggest_limits"
        except SafeJointsError as exc2:
            print(f"  refused: {type(exc2).__name__}: {_short(exc2)}")
            return None
    u = env.unwrapped
    print(f"  env ddq_max {np.round(u.joint_limits.ddq_max, 3).tolist()} rad/s²")
    held = u.held_range
    for j in np.flatnonzero(held.narrowed):
        lo, hi = u.model.jnt_range[u.model.joint(u.joint_names[j]).id]
        print(f"  {u.joint_names[j]}: guarded positions [{held.q_low[j]:.4f}, {held.q_high[j]:.4f}] of the range "
              f"[{lo:.4f}, {hi:.4f}] rad (its servo's target range, for {held.need_low[j]:.4g} .. "
              f"{held.need_high[j]:.4g} N m)")
    return make, which


def _made(make: dict, contacts: bool, tolerance: float | None = None) -> gym.Env:
    env = gym.make("SafeJoints/JointReach-v0", **make)
    model = env.unwrapped.model
    if not contacts:  # before wrapping: the wrapper reads the disable flags when it is built
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    if tolerance is not None:
        model.opt.tolerance, model.opt.iterations = tolerance, 1000
    return env


def impact_margins(make: dict, steps: int, seed: int, tolerance: float | None = None):
    """The arm's :class:`safe_joints.ImpactMargin` over ``steps`` random-control steps (its own contacts)."""
    env = _made(make, True, tolerance)
    margin = estimate_impact_margin(env, env.unwrapped.joint_limits.dq_max, joints=env.unwrapped.joint_names,
                                    steps=steps, seed=seed)
    env.close()
    print(f"  impact margins: {margin.contact_substeps} of {margin.substeps} substeps in contact, amplification "
          f"{np.round(margin.amplification, 3).tolist()}, velocity_margin "
          f"{np.round(margin.velocity_margin, 3).tolist()}")
    return margin


def cells(make: dict, frac: float, recorders: Recorders, seed: int, contacts: bool = True,
          tolerance: float | None = None, impacts=None) -> list:
    """The four wrapped envs of one arm with their recorders (built before the recorders' callback is set);
    ``impacts``: an ImpactMargin whose margins the wrappers get (the position margin at each cell's wbar)."""
    out = []
    for action in ("acceleration", "native"):
        for f in (0.0, frac):
            wbar, margins = 0.0, {}
            if impacts is not None:
                margins["velocity_margin"] = impacts.velocity_margin
            if f > 0 or impacts is not None:  # one probe: the wrapper's limits before the cell's wbar and margin
                probe = SafeJointsWrapper(_made(make, contacts, tolerance), action=action, **margins)
                if f > 0:
                    wbar = f * max_wbar(probe.bound_limits, probe.dt)
                if impacts is not None:
                    margins["position_margin"] = impacts.position_margin(probe.joint_limits.ddq_max,
                                                                         np.broadcast_to(wbar, impacts.dq_max.shape),
                                                                         probe.dt)
                probe.close()
            env = SafeJointsWrapper(_made(make, contacts, tolerance), action=action, wbar=wbar, **margins)
            rec = recorders.add(ContactRecorder(env.unwrapped, env.selection.names, env.joint_limits.dq_max, wbar,
                                                mode="uniform", seed=seed))
            out.append((action, f, env, rec))
    return out


def run_cell(env, rec: ContactRecorder, steps: int, seed: int) -> dict:
    """``steps`` random-policy steps; the counts."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    rec.episode_start()
    saturated = saturated_substeps = in_contact = saturated_in_contact = 0
    start = time.perf_counter()
    for _ in range(steps):
        rec.active, rec.contact = True, False
        try:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
        finally:
            rec.active = False
        saturated += bool(info["saturated"])
        saturated_substeps += int(info["saturated_substeps"])
        in_contact += rec.contact
        saturated_in_contact += bool(info["saturated"]) and rec.contact
        if terminated or truncated:
            rec.check_state()
            env.reset()
            rec.episode_start()
    rec.check_state()
    return dict(substeps=rec.substeps, violating_substeps=rec.violating_substeps, violations=rec.violations,
                worst=max(rec.worst, 0.0), saturated=saturated, saturated_substeps=saturated_substeps,
                saturated_in_contact=saturated_in_contact,
                in_contact=in_contact, seconds=time.perf_counter() - start, max_w=rec.max_w)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--xml", nargs="+", required=True, type=Path, help="arm MJCF files (named as in DATASHEET)")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--frac", type=float, default=0.3, help="wbar of the disturbed cells, a fraction of max_wbar")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--contacts-off", default="", help="arms (comma-separated) also run with contacts disabled")
    p.add_argument("--impact-margins", default="",
                   help="arms (comma-separated) whose contacts-on cells get margins derived from their impacts")
    p.add_argument("--scale", type=float, default=1.0, help="the datasheet dq_max times this (default 1)")
    p.add_argument("--reserve", type=float, default=0.25, help="suggest_limits' reserve (default 0.25)")
    p.add_argument("--tolerance", type=float, default=None,
                   help="MuJoCo's constraint solver tolerance to set (default: the model's own)")
    harness.add_out_argument(p)
    args = p.parse_args(argv)
    if not args.scale > 0:
        p.error(f"--scale must be positive. Got: {args.scale}")
    warnings.filterwarnings("ignore", message="Cannot cache compiled function")
    report = harness.Report(SCRIPT, argv)
    rows, refused = [], []
    for xml in args.xml:
        built = build(xml, args.scale, args.reserve)
        if built is None:
            refused.append(xml.stem)
            continue
        make, which = built
        for contacts in (True, False) if xml.stem in args.contacts_off.split(",") else (True,):
            arm = xml.stem if contacts else f"{xml.stem} (contacts off)"
            recorders = Recorders()
            derived = contacts and xml.stem in args.impact_margins.split(",")
            if derived:
                arm = f"{xml.stem} (impact margins)"
            try:
                impacts = impact_margins(make, args.steps, args.seed, args.tolerance) if derived else None
                arm_cells = cells(make, args.frac, recorders, args.seed, contacts, args.tolerance, impacts)
            except SafeJointsError as exc:
                print(f"  wrapper refused: {type(exc).__name__}: {_short(exc)}")
                refused.append(xml.stem)
                break
            recorders.install()
            try:
                for action, f, env, rec in arm_cells:
                    r = run_cell(env, rec, args.steps, args.seed)
                    rows.append([arm, which, action, f, args.steps, r["substeps"], r["violating_substeps"],
                                 r["violations"], r["worst"], r["saturated"], r["saturated_substeps"],
                                 r["saturated_in_contact"],
                                 r["in_contact"], r["seconds"]])
                    print(f"  {arm} {action:<12} wbar {f:.2f} max_wbar: {r['violating_substeps']} violating substeps "
                          f"of {r['substeps']} (largest excess {r['worst']:.2g}), saturated steps {r['saturated']} "
                          f"({r['saturated_in_contact']} in "
                          f"contact), substeps {r['saturated_substeps']}; steps in contact {r['in_contact']}; max "
                          f"|w|/wbar {r['max_w']:.3f}; {r['seconds']:.0f} s", flush=True)
            finally:
                mujoco.set_mjcb_control(None)
    print(f"# robust wrapper, random policy, violations counted by the mjcb_control recorder (nominal limits); "
          f"refused: {', '.join(refused) or 'none'}")
    report.table("cells", HEADER, rows, ["", "", "", ".2f", "d", "d", "d", "d", ".2g", "d", "d", "d", "d", ".0f"])
    report.data["refused"] = refused
    report.target("recorded violating substeps", sum(r[6] for r in rows), "==", 0, fmt="d")
    report.target("saturated steps at wbar = 0 outside contacts", sum(r[9] - r[11] for r in rows if r[3] == 0),
                  "==", 0, fmt="d")
    return report.finish(args.out, check=True)


if __name__ == "__main__":
    sys.exit(main())
