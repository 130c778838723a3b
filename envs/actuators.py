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

from safe_joints import ActuatorModel, UnsupportedEnvError, actuator_model, torque_limit

__all__ = ["MOTOR", "POSITION_SERVO", "actuator_kind", "joint_torque_limit"]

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
