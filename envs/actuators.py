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

from safe_joints import UnsupportedEnvError
from safe_joints.engine.actuators import ActuatorModel, actuator_model, torque_limit

__all__ = ["MOTOR", "POSITION_SERVO", "ServoTargetRangeWarning", "actuator_kind", "joint_torque_limit",
           "servo_target_shortfall"]

MOTOR, POSITION_SERVO = "motor", "position"


class ServoTargetRangeWarning(UserWarning):
    """A position servo's ``ctrlrange`` limits its torque near the joint limits before ``forcerange``
    does, so a ``ddq_max`` derived from ``forcerange`` may not be deliverable there."""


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
    only through the state, see :func:`servo_target_shortfall`)."""
    am = _model_of(model, a)
    return np.inf if am is None else float(torque_limit(am)[0])


def servo_target_shortfall(model: mujoco.MjModel, a: int, q_range: np.ndarray, dq_max: float) -> float:
    """How far a position servo's ``ctrlrange`` falls short of never limiting its force (control units).

    MuJoCo's servo force is ``kp (c - L) - kv dL/dt`` with ``L = gear q`` the actuator length, so
    anywhere in ``q_range`` (``(2,)``, rad) at ``|dq| <= dq_max`` (rad/s) the servo reaches both
    ends of its force limit ``[F_low, F_high]`` (``forcerange``, narrowed by the joint's
    ``actuatorfrcrange`` divided by the gear) iff ``ctrlrange`` covers the range of ``L``
    widened by ``(F_high + kv |gear| dq_max) / kp`` above and ``(-F_low + kv |gear| dq_max) / kp``
    below. Returns the larger shortfall of the two ends (0 where it covers them; also 0 for a motor,
    and for a servo without any torque limit, whose force then has no state-free limit).
    """
    am = _model_of(model, a)
    if _kind(am) != POSITION_SERVO:
        return 0.0
    gear, kp, kv = am.gear[0], am.gain[0], _kv(am)
    length = sorted((gear * q_range[0], gear * q_range[1]))
    rate = kv * abs(gear) * dq_max
    by_joint = sorted((am.torque_low[0] / gear, am.torque_high[0] / gear))  # actuatorfrcrange as a force
    force_high, force_low = min(am.force_high[0], by_joint[1]), max(am.force_low[0], by_joint[0])
    need_high = length[1] + (force_high + rate) / kp
    need_low = length[0] - (-force_low + rate) / kp
    short = max(am.ctrl_low[0] - need_low, need_high - am.ctrl_high[0], 0.0)
    return float(short) if np.isfinite(short) else 0.0
