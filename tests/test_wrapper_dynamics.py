"""SafeJointsWrapper's physics: the acceleration it commands is the one the simulator applies (Euler,
RK4, implicitfast), the compiled substep loop and the Python hook loop agree, bounded disturbances
never push a joint out with method="robust" but do with "viability"/"naive", and random states of the
kernel stay inside the limits for any action.

Everything is measured with :class:`wrapped_envs.SubstepRecorder`, a substep hook of the tests that
reads the state from ``MjData`` after every physics substep (not from the wrapper's ``info``).
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from wrapped_envs import (
    PUSHER_CHAIN,
    PUSHER_DQ_MAX,
    TOL,
    NoOpHook,
    SubstepRecorder,
    actuated_joint_names,
    random_rollout,
    wrap,
    write_env,
)

import envs
from safe_joints import SafeJointsWrapper, max_wbar

ACCEL_TOL = 1e-6  # rad/s²

# A damped, motor-driven planar 2-link arm under gravity, integrated with implicitfast.
ARM_IMPLICITFAST = """<mujoco model="damped_arm">
  <compiler angle="radian"/>
  <option timestep="0.005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 1 0" range="-1.5 1.5" damping="2.0" armature="0.05"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.0" contype="0" conaffinity="0"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-2 2" damping="1.0" armature="0.02"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.6" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m_shoulder" joint="shoulder" gear="2" ctrlrange="-10 10"/>
    <motor name="m_elbow" joint="elbow" gear="1" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
"""
ARM_DQ_MAX = 3.0


def implicitfast_arm(tmp_path, **kwargs):
    env = write_env(tmp_path, ARM_IMPLICITFAST, frame_skip=4)
    wrapped = SafeJointsWrapper(env, dq_max=ARM_DQ_MAX, **kwargs)
    return wrapped, SubstepRecorder(env, ["shoulder", "elbow"], ARM_DQ_MAX)


# ------------------------------ realised acceleration
@pytest.mark.parametrize(("env_id", "integrator", "action"), [
    ("Pusher-v5", "Euler", "acceleration"), ("Reacher-v5", "RK4", "acceleration"),
    ("Pusher-v5", "Euler", "native"), ("Reacher-v5", "RK4", "native"),
])
def test_realised_acceleration_equals_the_command(env_id, integrator, action):
    """Without disturbance, (dq_end - dq_start)/h of every substep equals info["acceleration"] to 1e-6
    on every step where no control saturated (Pusher: Euler with joint damping; Reacher: RK4)."""
    wrapped, rec = wrap(env_id, action=action)
    assert wrapped.loop.integrator == integrator
    stats = random_rollout(wrapped, rec, 1500, seed=3)
    unsaturated = ~stats["saturated"]
    assert unsaturated.mean() > 0.95
    assert stats["accel_error"][unsaturated].max() < ACCEL_TOL


def test_realised_acceleration_implicitfast_damped_arm(tmp_path):
    """The same on a damped 2-link arm under gravity with integrator="implicitfast" (damping treated
    implicitly, so the torque must include h * damping * a); nothing violates."""
    wrapped, rec = implicitfast_arm(tmp_path)
    assert wrapped.loop.integrator == "implicitfast"
    stats = random_rollout(wrapped, rec, 2000, seed=4)
    unsaturated = ~stats["saturated"]
    assert unsaturated.mean() > 0.95
    assert stats["accel_error"][unsaturated].max() < ACCEL_TOL
    assert stats["recount"].sum() == 0


def test_implicitfast_arm_reaches_its_limits_without_crossing(tmp_path):
    """Always +1 on the implicitfast arm: the joints end up within 0.02 rad of q_max and stay below it
    at every substep, with |dq| <= dq_max (the narrowing keeps h dq_max / 2 = 7.5 mrad)."""
    wrapped, rec = implicitfast_arm(tmp_path)
    wrapped.reset(seed=0)
    qs = []
    for _ in range(150):
        rec.clear()
        _, _, _, _, info = wrapped.step(np.ones(2))
        assert rec.violations() == 0 and info["violations"] == 0
        qs += rec.q
    q = np.array(qs)
    assert np.all(q <= rec.hi + TOL)
    assert np.all(rec.hi - q[-1] < 0.02)


def test_native_action_inside_the_bounds_passes_through():
    """action="native" on Reacher-v5 (no contacts): small controls are inside the bounds, so the
    wrapper does not intervene and the first substep applies exactly the given controls."""
    wrapped, rec = wrap("Reacher-v5", action="native")
    wrapped.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        ctrl = rng.uniform(-0.05, 0.05, 2)
        rec.clear()
        _, _, _, _, info = wrapped.step(ctrl)
        assert info["intervention"] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(rec.ctrl0[0], ctrl, rtol=0, atol=1e-9)


def test_native_action_outside_the_bounds_is_changed():
    """action="native": a control that would push Pusher's elbow through its limit (it starts on it)
    is replaced by the braking acceleration; the intervention is reported."""
    wrapped, rec = wrap("Pusher-v5", action="native")
    wrapped.reset(seed=0)
    rec.clear()
    _, _, _, _, info = wrapped.step(np.full(7, 2.0))
    assert info["intervention"] > 0.0
    elbow = actuated_joint_names(wrapped.unwrapped.model).index("r_elbow_flex_joint")
    assert info["acceleration"][elbow] < 0.0
    assert np.all(np.array(rec.q)[:, elbow] <= 0.0)


# ------------------------------ compiled vs Python loop
@pytest.mark.parametrize("method", ["robust", "naive"])
def test_compiled_loop_matches_the_python_hook_loop(method):
    """With the wrapper as the only hook Pusher-v5 runs the compiled substep loop; with any other hook
    the Python loop. Same seed and actions: same trajectory (to 1e-12), same info. So the recounts of
    the other tests, which need a hook, also speak for the compiled path."""
    fast, _ = wrap("Pusher-v5", recorder=False, method=method)
    slow, _ = wrap("Pusher-v5", recorder=False, method=method)
    slow.loop.add(NoOpHook())
    rng = np.random.default_rng(8)
    fast.reset(seed=8)
    slow.reset(seed=8)
    policy_push = method == "naive"  # naive + pushing up gives violations to compare
    total_violations = 0
    for _ in range(300):
        action = np.ones(7) if policy_push else rng.uniform(-1, 1, 7)
        out_f, out_s = fast.step(action), slow.step(action)
        np.testing.assert_allclose(out_f[0], out_s[0], rtol=0, atol=1e-12)
        for key in ("violations", "saturated", "recovering"):
            assert out_f[4][key] == out_s[4][key], key
        np.testing.assert_allclose(out_f[4]["acceleration"], out_s[4]["acceleration"], rtol=0, atol=1e-12)
        total_violations += out_f[4]["violations"]
        if out_f[3]:
            fast.reset()
            slow.reset()
    if policy_push:
        assert total_violations > 0


# ------------------------------ disturbances
def _disturbed(env_id, kind, method, frac=0.9, dq_max=None, order="inner"):
    """SafeJointsWrapper(DisturbanceWrapper(env)) (or the other order) with wbar = frac * max_wbar of
    the wrapper's narrowed limits; ddq_max fixed from a wbar = 0 probe so every method shares it."""
    kwargs = {} if dq_max is None else {"dq_max": dq_max}
    probe = SafeJointsWrapper(gym.make(env_id), **kwargs)
    wbar = frac * max_wbar(probe.bound_limits, probe.dt)
    kwargs["ddq_max"] = probe.joint_limits.ddq_max
    env = gym.make(env_id)
    disturbance = envs.make_disturbance(kind, wbar=wbar)
    if order == "inner":
        wrapped = SafeJointsWrapper(envs.DisturbanceWrapper(env, disturbance), wbar=wbar, method=method, **kwargs)
    else:
        wrapped = envs.DisturbanceWrapper(SafeJointsWrapper(env, wbar=wbar, method=method, **kwargs), disturbance)
    rec = SubstepRecorder(env, actuated_joint_names(env.unwrapped.model), probe.joint_limits.dq_max)
    return wrapped, rec, wbar


def _disturbed_rollout(wrapped, rec, steps, seed, wbar):
    """Random actions through a disturbed stack. Returns a dict: ``recount`` (independent count),
    ``reported`` (sum of info["violations"]), ``after_saturation`` (recount on steps of episodes in
    which a control had saturated before or at that step), ``saturated_steps``, ``worst`` (max
    |realised - a - w| over the steps before the episode's first saturation: once a joint has been
    pushed onto its limit, MuJoCo's soft limit constraint reacts to ``w`` too, which no controller
    that does not know ``w`` can cancel)."""
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    out = dict(recount=0, reported=0, after_saturation=0, saturated_steps=0, worst=0.0)
    saturated_in_episode = False
    for _ in range(steps):
        rec.clear()
        _, _, terminated, truncated, info = wrapped.step(rng.uniform(-1, 1, wrapped.action_space.shape))
        w = info["disturbance"]
        assert w.shape == (len(rec.accel), wbar.shape[0])
        assert np.all(np.abs(w) <= wbar + 1e-12)
        assert np.any(w != 0.0)
        saturated_in_episode |= info["saturated"]
        out["saturated_steps"] += info["saturated"]
        out["recount"] += rec.violations()
        out["after_saturation"] += rec.violations() if saturated_in_episode else 0
        out["reported"] += info["violations"]
        if not saturated_in_episode:
            out["worst"] = max(out["worst"], float(np.abs(np.array(rec.accel) - info["acceleration"] - w).max()))
        if terminated or truncated:
            wrapped.reset()
            saturated_in_episode = False
    return out


@pytest.mark.parametrize("kind", ["uniform", "adversarial"])
def test_robust_method_never_violates_under_bounded_disturbance(kind):
    """ArmReach (no contacts): |w| <= wbar = 0.9 max_wbar at every substep (envs.DisturbanceWrapper) and
    method="robust" with that wbar: 0 violations over 2500 random steps, no saturation, and the
    disturbance really reaches the joints (realised acceleration = command + w at every substep)."""
    wrapped, rec, wbar = _disturbed("SafeJoints/ArmReach-v0", kind, "robust")
    out = _disturbed_rollout(wrapped, rec, 2500, seed=5, wbar=wbar)
    assert out["recount"] == 0 and out["reported"] == 0
    assert out["saturated_steps"] == 0
    assert out["worst"] < ACCEL_TOL


@pytest.mark.parametrize("kind", ["uniform", "adversarial"])
def test_robust_method_under_disturbance_on_pusher(kind):
    """Pusher-v5, same setting: no violation in any episode before a control saturates. Saturation
    happens when the wrist hits the table (contact forces far beyond the ctrlrange, see
    test_wrapper.test_pusher_pressing_on_the_table_saturates_before_it_violates); the few violations
    that follow in that episode are counted and must stay rare."""
    wrapped, rec, wbar = _disturbed("Pusher-v5", kind, "robust", dq_max=PUSHER_DQ_MAX)
    out = _disturbed_rollout(wrapped, rec, 2500, seed=5, wbar=wbar)
    assert out["recount"] == out["after_saturation"]
    assert out["reported"] == out["recount"]
    assert out["saturated_steps"] < 0.01 * 2500
    assert out["recount"] < 0.002 * 2500 * 5 * 7
    assert out["worst"] < ACCEL_TOL


def test_disturbance_wrapper_outside_works_the_same():
    """DisturbanceWrapper(SafeJointsWrapper(env)) (the other nesting) is just as safe on ArmReach."""
    wrapped, rec, wbar = _disturbed("SafeJoints/ArmReach-v0", "adversarial", "robust", order="outer")
    out = _disturbed_rollout(wrapped, rec, 1000, seed=6, wbar=wbar)
    assert out["recount"] == 0
    assert out["worst"] < ACCEL_TOL


@pytest.mark.parametrize("kind", ["uniform", "adversarial"])
@pytest.mark.parametrize("method", ["viability", "naive"])
@pytest.mark.parametrize(("env_id", "dq_max"), [("SafeJoints/ArmReach-v0", None), ("Pusher-v5", PUSHER_DQ_MAX)])
def test_non_robust_methods_violate_under_the_same_disturbance(env_id, dq_max, method, kind):
    """Same stack, same wbar, method="viability" or "naive": the disturbance pushes joints out (a random
    policy suffices, no adversarial policy needed); the wrapper's count equals the recount."""
    wrapped, rec, wbar = _disturbed(env_id, kind, method, dq_max=dq_max)
    out = _disturbed_rollout(wrapped, rec, 2500, seed=5, wbar=wbar)
    assert out["recount"] - out["after_saturation"] > 0  # not only the contact effect seen on Pusher
    assert out["reported"] == out["recount"]


def test_margins_hold_the_narrowed_limits_and_reach_them():
    """position_margin / velocity_margin on ArmReach under the adversarial disturbance (|w| = wbar toward the
    limit): an independent recount against the *narrowed* limits (range shrunk by the margin on both
    sides, |dq| <= dq_max - velocity_margin) sees 0 violations over 1500 steps of a policy that pushes
    every joint at full acceleration toward a limit, and the joints do get close to those limits."""
    env_id, steps = "SafeJoints/ArmReach-v0", 1500
    limits = gym.make(env_id).unwrapped.joint_limits
    position_margin, velocity_margin = 0.1, 0.2 * limits.dq_max
    kwargs = dict(position_margin=position_margin, velocity_margin=velocity_margin)
    probe = SafeJointsWrapper(gym.make(env_id), **kwargs)
    wbar = 0.9 * max_wbar(probe.bound_limits, probe.dt)
    env = gym.make(env_id)
    wrapped = SafeJointsWrapper(envs.DisturbanceWrapper(env, envs.make_disturbance("adversarial", wbar=wbar)),
                                wbar=wbar, **kwargs)
    names = actuated_joint_names(env.unwrapped.model)
    rec = SubstepRecorder(env, names, limits.dq_max - velocity_margin)
    rec.lo, rec.hi = limits.q_min + position_margin, limits.q_max - position_margin
    rng = np.random.default_rng(11)
    wrapped.reset(seed=11)
    direction = np.ones(len(names))
    violations, q_seen, dq_seen = 0, [], []
    for k in range(steps):
        if k % 30 == 0:
            direction = rng.choice([-1.0, 1.0], len(names))
        rec.clear()
        _, _, terminated, truncated, info = wrapped.step(direction)
        assert not info["saturated"]
        violations += rec.violations()
        q_seen.append(np.array(rec.q))
        dq_seen.append(np.array(rec.dq))
        if terminated or truncated:
            wrapped.reset()
    q, dq = np.concatenate(q_seen), np.concatenate(dq_seen)
    assert violations == 0
    reach = 0.05 * limits.q_range
    assert np.all(q.max(axis=0) > rec.hi - reach) and np.all(q.min(axis=0) < rec.lo + reach)
    assert np.all(np.abs(dq).max(axis=0) > 0.9 * rec.dq_max)


# ------------------------------ states of the kernel
def _kernel_states(wrapped, rng, m, edge_fraction=0.5):
    """``m`` random joint states ``(q, dq)`` of the wrapper's documented kernel (wbar = 0 here):
    ``p = q - h dq / 2`` in the limits narrowed by ``h dq_max / 2``, ``|dq| <= dq_max``,
    ``-sqrt(2 A (p - q_min')) <= dq <= sqrt(2 A (q_max' - p))`` with ``A = ddq_max - wbar``.
    About ``edge_fraction`` of the joints get a velocity within 10 % of the kernel's edge."""
    lim = wrapped.joint_limits
    h = wrapped.loop.timestep
    A = lim.ddq_max - wrapped.wbar
    lo, hi = lim.q_min + h * lim.dq_max / 2, lim.q_max - h * lim.dq_max / 2
    n = lo.shape[0]
    p = rng.uniform(lo, hi, (m, n))
    up = np.minimum(lim.dq_max, np.sqrt(2 * A * (hi - p)))
    down = np.minimum(lim.dq_max, np.sqrt(2 * A * (p - lo)))
    toward_up = rng.random((m, n)) < 0.5
    edge = rng.random((m, n)) < edge_fraction
    scale = np.where(edge, rng.uniform(0.9, 1.0, (m, n)), rng.uniform(0.0, 1.0, (m, n)))
    dq = np.where(toward_up, scale * up, -scale * down)
    return p + h * dq / 2, dq


@pytest.mark.parametrize(("env_id", "contacts", "kind"), [("Pusher-v5", False, None), ("Pusher-v5", True, None),
                                                           ("SafeJoints/ArmReach-v0", False, "adversarial")])
def test_any_kernel_state_and_any_action_stay_inside(env_id, contacts, kind):
    """Property: 400 random states of the kernel (half of the joints near its edge) set directly into
    qpos/qvel, one random action each -> every substep inside the nominal limits, and no state is
    treated as outside the kernel. Pusher without disturbance, with its contacts switched off and on;
    ArmReach with an adversarial |w| <= 0.9 max_wbar and the robust kernel of that wbar. With contacts,
    random arm configurations can start inside the table, whose contact forces saturate the motors:
    those samples are skipped (at most a third of them) and the rest must stay inside."""
    if kind is None:
        wrapped, rec = wrap(env_id)
    else:
        wrapped, rec, _ = _disturbed(env_id, kind, "robust")
    base = wrapped.unwrapped
    if not contacts:
        base.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    wrapped.reset(seed=0)
    qpos0, qvel0 = base.data.qpos.copy(), np.zeros(base.model.nv)
    rng = np.random.default_rng(11)
    Q, DQ = _kernel_states(wrapped, rng, 400)
    skipped = 0
    for q, dq in zip(Q, DQ, strict=True):
        qpos, qvel = qpos0.copy(), qvel0.copy()
        qpos[rec.qadr] = q
        qvel[rec.dadr] = dq
        base.set_state(qpos, qvel)
        rec.clear()
        _, _, _, _, info = wrapped.step(rng.uniform(-1, 1, wrapped.action_space.shape))
        if info["saturated"]:
            skipped += 1
            continue
        assert not info["recovering"], (q, dq)
        assert rec.violations() == 0, (q, dq, np.array(rec.q), np.array(rec.dq))
    assert skipped <= (400 // 3 if contacts else 0)


# ------------------------------ joint subsets
@pytest.mark.parametrize("k", [2, 4])
def test_joint_subset_with_passive_children(k):
    """``joints=`` the first k joints of Pusher's arm chain: the unselected wrist joints hang from the
    selected ones and feed their accelerations back through the mass matrix, and hit their joint
    limits and the table; their motors pass through (extra action entries, held at 0 here: the
    middle of their control range). The inverse dynamics solves for the wrist's motion under those
    constraints, so the selected joints still realise the command (recorded per substep, to 1e-6,
    whenever no control saturated) and never leave their limits."""
    wrapped, rec = wrap("Pusher-v5", joints=PUSHER_CHAIN[:k])
    # MuJoCo's forward constraint solver stops at opt.tolerance (1e-8 in Pusher): on the wrist's table
    # contacts that leaves the realised acceleration up to ~1e-4 off the exact solution; a tighter
    # tolerance shows the inverse dynamics itself is exact
    wrapped.unwrapped.model.opt.tolerance = 1e-12
    assert wrapped.action_space.shape == (7,)
    assert wrapped.selection.tree_dofs.size == 7 - k
    rng = np.random.default_rng(2)

    def policy(_):
        action = np.zeros(7)
        action[:k] = rng.uniform(-1, 1, k)
        return action

    stats = random_rollout(wrapped, rec, 400, seed=2, policy=policy)
    unsaturated = ~stats["saturated"]
    assert unsaturated.mean() > 0.95
    assert stats["accel_error"][unsaturated].max() < ACCEL_TOL
    assert stats["recount"][~stats["after_saturation"]].sum() == 0
