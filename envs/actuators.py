"""What kind of actuator drives a joint, and the largest torque it can give.

The joint-space tasks (:mod:`envs.joint_target_env`) accept two kinds: torque *motors* (MJCF
``<motor>``: an action is a torque) and *position servos* (MJCF ``<position>``: an action is a joint
position target, the force ``kp (ctrl - q) - kv dq`` is clamped to ``forcerange``).
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["MOTOR", "POSITION_SERVO", "actuator_kind", "joint_torque_limit"]

MOTOR, POSITION_SERVO = "motor", "position"


def actuator_kind(model: mujoco.MjModel, a: int) -> str | None:
    """``"motor"``, ``"position"`` (servo) or None (any other actuator) for actuator ``a``.

    A motor has no dynamics, a fixed gain and no bias (force = gain ctrl). MJCF's ``<position>``
    compiles to a fixed gain ``kp`` and an affine bias ``(0, -kp, -kv)`` (force = kp (ctrl - q) - kv dq).
    """
    dyn, gain, bias = int(model.actuator_dyntype[a]), int(model.actuator_gaintype[a]), int(model.actuator_biastype[a])
    if dyn != int(mujoco.mjtDyn.mjDYN_NONE) or gain != int(mujoco.mjtGain.mjGAIN_FIXED):
        return None
    kp = model.actuator_gainprm[a, 0]
    if bias == int(mujoco.mjtBias.mjBIAS_NONE):
        return MOTOR
    biasprm = model.actuator_biasprm[a]
    affine = bias == int(mujoco.mjtBias.mjBIAS_AFFINE)
    if affine and kp > 0 and biasprm[0] == 0 and biasprm[1] == -kp and biasprm[2] <= 0:
        return POSITION_SERVO
    return None


def joint_torque_limit(model: mujoco.MjModel, a: int) -> float:
    """Largest joint torque actuator ``a`` can give in both directions, N m (inf if unlimited).

    Motor: the smaller end of ``|ctrlrange|`` times ``|gain gear|``, and its ``forcerange`` if limited;
    position servo: its ``forcerange`` times ``|gear|`` (MuJoCo clamps the actuator force to it).
    """
    gear = abs(model.actuator_gear[a, 0])
    limit = np.inf
    if model.actuator_forcelimited[a]:
        lo, hi = model.actuator_forcerange[a]
        limit = min(-lo, hi) * gear
    if actuator_kind(model, a) == MOTOR and model.actuator_ctrllimited[a]:
        lo, hi = model.actuator_ctrlrange[a]
        limit = min(limit, min(-lo, hi) * abs(model.actuator_gainprm[a, 0]) * gear)
    return float(limit)
