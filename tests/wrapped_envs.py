"""Wrapped MuJoCo environments and the independent recount shared by the test modules.

* :class:`SubstepRecorder`: an independent :class:`safe_joints.SubstepHook` that reads ``qpos``/``qvel``
  after every physics substep and compares them with the model's ``jnt_range`` and the ``dq_max`` the
  test passed. It also records the velocity at the start of each substep, so
  ``(dq_end - dq_start) / h`` is the acceleration the simulator really applied. The violation counts
  of the tests come from it, never from the wrapper.
* :class:`NoOpHook`: a hook that does nothing (attaching it makes the substep loop run from Python).
* :func:`wrap`, :func:`random_rollout`: a wrapped Gymnasium env with a recorder on its joints, and
  random actions through it with per-step statistics.
* :class:`XmlEnv`, :func:`write_env`, :func:`mjcf`, :func:`hinge_xml`: the smallest Gymnasium
  ``MujocoEnv`` around an MJCF string written to a test's ``tmp_path``.

The lighter helpers (message regexes, the quiet env checker) are in ``helpers.py``, the fixtures in
``conftest.py``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.spaces import Box

from safe_joints import SafeJointsWrapper, SubstepHook, SubstepLoop

TOL = 1e-9  # rad, rad/s: slack of the recount (MuJoCo's state is float64)
PUSHER_DQ_MAX = 1.0
REACHER_DQ_MAX = 5.0
PUSHER_CHAIN = ["r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint", "r_elbow_flex_joint"]


# ------------------------------ the independent recount
def joint_indices(model: mujoco.MjModel, names) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(qpos_adr, dof_adr, range (n, 2), limited)`` of the named joints, straight from the model."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in names]
    assert min(ids) >= 0, names
    ids = np.array(ids)
    return (model.jnt_qposadr[ids].copy(), model.jnt_dofadr[ids].copy(), model.jnt_range[ids].copy(),
            model.jnt_limited[ids].astype(bool))


def actuated_joint_names(model: mujoco.MjModel) -> list[str]:
    """Names of the joints driven by the model's actuators, in actuator order."""
    joint = mujoco.mjtObj.mjOBJ_JOINT
    return [mujoco.mj_id2name(model, joint, int(model.actuator_trnid[a, 0])) for a in range(model.nu)]


class SubstepRecorder(SubstepHook):
    """Independent per-substep record of some joints: state after every substep and applied acceleration.

    Attributes (lists, one entry per substep since the last :meth:`clear`):
        q, dq: ``(n,)`` positions and velocities after the substep's integration.
        accel: ``(n,)`` ``(dq_after - dq_before) / h``, the acceleration the integrator applied.
        ctrl0: ``data.ctrl`` seen at the first :meth:`apply` of each substep (after the hooks added
            before this one), ``(nu,)``.
    """

    def __init__(self, env: gym.Env, names, dq_max) -> None:
        self.loop = SubstepLoop.attach(env)
        model = self.loop.model
        self.names = list(names)
        self.qadr, self.dadr, rng, self.limited = joint_indices(model, self.names)
        self.lo, self.hi = rng[:, 0], rng[:, 1]
        self.dq_max = np.broadcast_to(np.asarray(dq_max, dtype=float), (len(self.names),)).copy()
        self.h = float(model.opt.timestep)
        self._v0 = np.zeros(len(self.names))
        self._first_apply = False
        self.clear()
        self.loop.add(self)

    def clear(self) -> None:
        self.q, self.dq, self.accel, self.ctrl0 = [], [], [], []

    def begin_substep(self, model, data, substep):
        self._v0 = data.qvel[self.dadr].copy()
        self._first_apply = True

    def apply(self, model, data):
        if self._first_apply:
            self.ctrl0.append(data.ctrl.copy())
            self._first_apply = False

    def end_substep(self, model, data, substep):
        dq = data.qvel[self.dadr].copy()
        self.q.append(data.qpos[self.qadr].copy())
        self.dq.append(dq)
        self.accel.append((dq - self._v0) / self.h)

    def outside(self) -> np.ndarray:
        """``(substeps, n)`` bool: joint outside its nominal position or velocity limits (+ TOL)."""
        if not self.q:
            return np.zeros((0, len(self.names)), dtype=bool)
        q, dq = np.array(self.q), np.array(self.dq)
        pos = self.limited & ((q > self.hi + TOL) | (q < self.lo - TOL))
        return pos | (np.abs(dq) > self.dq_max + TOL)

    def violations(self) -> int:
        """Number of (substep, joint) entries outside the limits since the last :meth:`clear`."""
        return int(self.outside().sum())


class NoOpHook(SubstepHook):
    """A hook that does nothing: attaching it makes the loop call the wrapper's controller from Python."""


def wrap(env_id: str, *, recorder: bool = True, dq_max: float | None = None, make_kwargs=None, **kwargs):
    """``SafeJointsWrapper(gym.make(env_id))`` and, if asked, a :class:`SubstepRecorder` on its joints."""
    env = gym.make(env_id, **(make_kwargs or {}))
    if dq_max is None:
        dq_max = {"Pusher-v5": PUSHER_DQ_MAX, "Reacher-v5": REACHER_DQ_MAX}[env_id]
    wrapped = SafeJointsWrapper(env, dq_max=dq_max, **kwargs)
    rec = None
    if recorder:
        names = kwargs.get("joints") or actuated_joint_names(env.unwrapped.model)
        rec = SubstepRecorder(env, names, dq_max)
    return wrapped, rec


def random_rollout(wrapped, rec: SubstepRecorder, steps: int, seed: int, policy=None):
    """Run ``steps`` steps (resetting at episode ends); per-step stats as a dict of arrays:
    ``recount`` (independent violation count), ``info_violations``, ``saturated``,
    ``after_saturation`` (a control saturated at this or an earlier step of the episode) and
    ``accel_error`` (max |realised - info["acceleration"]| over the step's substeps)."""
    rng = np.random.default_rng(seed)
    wrapped.reset(seed=seed)
    low, high = wrapped.action_space.low, wrapped.action_space.high
    out = {"recount": [], "info_violations": [], "saturated": [], "after_saturation": [], "accel_error": []}
    saturated_in_episode = False
    for _ in range(steps):
        action = rng.uniform(low, high) if policy is None else policy(wrapped)
        rec.clear()
        _, _, terminated, truncated, info = wrapped.step(action)
        saturated_in_episode |= info["saturated"]
        out["recount"].append(rec.violations())
        out["info_violations"].append(info["violations"])
        out["saturated"].append(info["saturated"])
        out["after_saturation"].append(saturated_in_episode)
        out["accel_error"].append(float(np.max(np.abs(np.array(rec.accel) - info["acceleration"]))))
        if terminated or truncated:
            wrapped.reset()
            saturated_in_episode = False
    return {k: np.array(v) for k, v in out.items()}


# ------------------------------ small MJCF environments
class XmlEnv(MujocoEnv):
    """The smallest Gymnasium ``MujocoEnv`` around an MJCF file: observation ``[qpos, qvel]``, reward 0.

    The start state is ``qpos0`` plus ``U[-noise, noise]``, at rest.
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}

    def __init__(self, xml_path: str, frame_skip: int = 4, noise: float = 0.05, **kwargs) -> None:
        MujocoEnv.__init__(self, str(xml_path), frame_skip, observation_space=None, **kwargs)
        self.noise = noise
        self.observation_space = Box(-np.inf, np.inf, (self.model.nq + self.model.nv,), np.float64)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel])

    def step(self, action):
        self.do_simulation(action, self.frame_skip)
        return self._obs(), 0.0, False, False, {}

    def reset_model(self) -> np.ndarray:
        qpos = self.init_qpos + self.np_random.uniform(-self.noise, self.noise, self.model.nq)
        self.set_state(qpos, self.init_qvel)
        return self._obs()


def write_env(tmp_path: Path, xml: str, name: str = "model.xml", max_episode_steps: int = 200, **kwargs) -> gym.Env:
    """Write ``xml`` to ``tmp_path / name`` and return a time-limited :class:`XmlEnv` on it."""
    path = tmp_path / name
    path.write_text(xml)
    return gym.wrappers.TimeLimit(XmlEnv(str(path), **kwargs), max_episode_steps)


def mjcf(body: str, actuators: str, option: str = '<option timestep="0.01"/>') -> str:
    """An MJCF document (angles in radians) of a worldbody ``body`` and its ``actuators``."""
    return f"""<mujoco>
  <compiler angle="radian"/>
  {option}
  <worldbody>{body}</worldbody>
  <actuator>{actuators}</actuator>
</mujoco>
"""


HINGE_BODY = """<body name="link">
  <joint name="hinge" type="hinge" axis="0 1 0" {attrs}/>
  <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1" contype="0" conaffinity="0"/>
</body>"""
MOTOR = '<motor name="m" joint="{joint}" gear="1" ctrlrange="-5 5"/>'


HINGE_MOTOR = MOTOR.format(joint="hinge")


def hinge_xml(attrs: str = 'range="-1 1"', actuators: str = HINGE_MOTOR, option: str | None = None) -> str:
    """One link on a hinge named ``hinge`` (joint attributes ``attrs``), driven by ``actuators``."""
    kwargs = {} if option is None else {"option": option}
    return mjcf(HINGE_BODY.format(attrs=attrs), actuators, **kwargs)
