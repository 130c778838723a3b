"""Which of the two actuator kinds the joint-space tasks accept drives a joint, and its torque limit.

The tasks (:mod:`envs.joint_target_env`) accept torque *motors* (MJCF ``<motor>``: an action is a
torque) and *position servos* (MJCF ``<position>``: an action is a joint position target, the force
``kp (ctrl - q) - kv dq`` is clamped to ``forcerange``). Both are read through
:func:`safe_joints.engine.actuators.actuator_model`, the one reading of MuJoCo's actuator force law, so
this module only names the two special cases of it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from safe_joints import ActuatorModel, JointIndices, ParameterError, UnsupportedEnvError, actuator_model, torque_limit

__all__ = ["MOTOR", "POSITION_SERVO", "actuator_kind", "check_two_sided", "joint_actuators", "joint_torque_limit",
           "limit_torques"]

MOTOR, POSITION_SERVO = "motor", "position"


def _model_of(model: mujoco.MjModel, a: int) -> ActuatorModel | None:
    if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
        return None
    try:
        return actuator_model(model, np.array([a]))
    except UnsupportedEnvError:  # activation state, nonlinear gain, ...: neither kind
        return None


def actuator_kind(model: mujoco.MjModel, a: int) -> str | None:
    """``"motor"``, ``"position"`` (servo) or None (any other actuator) for actuator ``a``.

    In the force law ``gain c + bias0 + bias_q q + bias_dq dq`` of
    :class:`~safe_joints.engine.actuators.ActuatorModel` a motor has no bias at all, and a position servo
    (MJCF ``<position>`` compiles to gain ``kp`` and bias ``(0, -kp, -kv)``) has ``gain > 0``,
    ``bias0 = 0``, ``bias_q = -gear gain`` and ``kv = -bias_dq / gear >= 0`` (force =
    ``kp (c - gear q) - kv gear dq``).
    """
    return _kind(_model_of(model, a))


def _kv(am: ActuatorModel) -> float:
    """A servo's ``kv``: ``bias_dq = gear biasprm[2]`` and ``biasprm[2] = -kv``, so the gear's sign cancels."""
    return -am.bias_dq[0] / am.gear[0]


def _kind(am: ActuatorModel | None) -> str | None:
    if am is None:
        return None
    if am.bias0[0] == 0 and am.bias_q[0] == 0 and am.bias_dq[0] == 0:
        return MOTOR  # any nonzero fixed gain (check_controllable refuses a zero one)
    if am.gain[0] > 0 and am.bias0[0] == 0 and am.bias_q[0] == -am.gear[0] * am.gain[0] and _kv(am) >= 0:
        return POSITION_SERVO
    return None


def joint_torque_limit(model: mujoco.MjModel, a: int) -> float:
    """Largest joint torque actuator ``a`` can give in both directions, N m (inf if unlimited):
    :func:`safe_joints.engine.actuators.torque_limit` (``forcerange`` times ``|gear|``, the joint's
    ``actuatorfrcrange``, and for a motor its ``ctrlrange``; a servo's target range limits its torque
    only through the state: :func:`safe_joints.held_range`, where the env's ``joint_limits`` keep it)."""
    am = _model_of(model, a)
    return np.inf if am is None else float(torque_limit(am)[0])


def joint_actuators(model: mujoco.MjModel, selection: JointIndices) -> np.ndarray:
    """The actuator of each selected joint, ``(n,)``: its one motor or position servo (joint transmission);
    ``ParameterError`` for a joint driven by none, several, or another kind."""
    actuators = []
    for name, j in zip(selection.names, selection.joint_ids):
        drivers = [a for a in range(model.nu) if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
                   and int(model.actuator_trnid[a, 0]) == int(j)]
        kinds = [actuator_kind(model, a) for a in drivers]
        if len(drivers) != 1 or kinds[0] is None:
            raise ParameterError(f"joint {name!r} must be driven by exactly one motor or position servo. "
                                 f"Got: {len(drivers)} actuators of kinds {kinds}")
        actuators.append(drivers[0])
    return np.asarray(actuators, dtype=np.intp)


def check_two_sided(model: mujoco.MjModel, selection: JointIndices, actuators: np.ndarray) -> None:
    """``ParameterError`` unless each joint's actuator (``actuators``, from :func:`joint_actuators`) has a
    positive torque limit both ways."""
    for name, a in zip(selection.names, actuators):
        limit = joint_torque_limit(model, int(a))
        if not limit > 0:
            raise ParameterError(f"the actuator of joint {name!r} must push both ways (a two-sided ctrlrange, "
                                 f"forcerange or actuatorfrcrange). Got: torque limit {limit}")


def limit_torques(model: mujoco.MjModel, joint_ids: np.ndarray, limits: np.ndarray) -> None:
    """Give the joints ``joint_ids`` the actuator torque limits ``±limits`` (N m, ``(n,)``): their
    ``actuatorfrcrange``, narrowed to them where the model has one (the tighter binds)."""
    for j, t in zip(joint_ids, limits):
        lo, hi = model.jnt_actfrcrange[j] if model.jnt_actfrclimited[j] else (-np.inf, np.inf)
        model.jnt_actfrcrange[j] = (max(lo, -t), min(hi, t))
        # MuJoCo's compiler resolves actuatorfrclimited="auto" into this flag; mj_fwdActuation reads the
        # flag and the range of the compiled model at every step, so the limit set here is enforced
        model.jnt_actfrclimited[j] = 1
