"""Which limits admit a given disturbance bound: :func:`~safe_joints.max_wbar` solved for the limits.

``max_wbar = ddq_max min(alpha_1, 1/3, alpha_3)`` (:mod:`safe_joints.core.viability`, with the corrected
``alpha_1``). For a required ``w`` this module gives, per joint, the interval of ``ddq_max`` and
the smallest ``dq_max`` or position range that make ``max_wbar >= w`` with the other limits
unchanged. Pure numpy (no MuJoCo).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .limits import JointLimits

__all__ = ["AdmissibleLimits", "limits_admitting"]


class AdmissibleLimits(NamedTuple):
    """Per joint, ``(n,)`` each; NaN where no such change of that one limit helps.

    ``ddq_max_low``, ``ddq_max_high``: rad/s², the interval of admissible ``ddq_max``;
    ``dq_max_needed``: rad/s, the smallest admissible ``dq_max`` (nominal, margins included);
    ``q_range_needed``: rad (m), the smallest admissible nominal ``q_max - q_min``.
    """

    ddq_max_low: np.ndarray
    ddq_max_high: np.ndarray
    dq_max_needed: np.ndarray
    q_range_needed: np.ndarray


def limits_admitting(bound: JointLimits, nominal: JointLimits, limited: np.ndarray, dt: float, half_h: float,
                     velocity_margin: np.ndarray, w: np.ndarray) -> AdmissibleLimits:
    """Per joint: the ``ddq_max`` interval and the ``dq_max`` / range that give ``max_wbar >= w``.

    ``bound``: the limits the bounds use (narrowed: positions by the margins and, under
    Euler/implicitfast, ``half_h dq_max``; velocity by ``velocity_margin``); ``nominal``: the
    robot's; ``limited``: bool ``(n,)``, joints with a position range; ``dt``: control period, s;
    ``half_h``: ``h / 2`` under Euler/implicitfast, else 0; ``w``: rad/s², ``(n,)``.

    ``max_wbar = ddq min(alpha_1, 1/3, alpha_3)`` (:func:`~safe_joints.max_wbar`), so ``w`` is
    admissible iff ``ddq >= 3 w``, ``ddq <= dq_b / dt - w`` (alpha_3) and ``dt² ddq² + (w dt² -
    R) ddq + w R <= 0`` (alpha_1), ``R``, ``dq_b`` the narrowed range and velocity limit.
    """
    ddq, dq_b, t2 = bound.ddq_max, bound.dq_max, dt * dt
    rng = np.where(limited, bound.q_range, np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        b = rng - w * t2
        disc = b * b - 4.0 * t2 * w * rng
        root = np.sqrt(np.where(disc >= 0, disc, np.nan))
        r_low = np.where(limited, (b - root) / (2 * t2), w)  # unlimited: alpha_1 = 1
        r_high = np.where(limited, (b + root) / (2 * t2), np.inf)
        low = np.maximum(np.maximum(3.0 * w, r_low), 0.0)
        high = np.minimum(r_high, dq_b / dt - w)
        empty = ~(low <= high)
        low, high = np.where(empty, np.nan, low), np.where(empty, np.nan, high)
        third_ok = ddq >= 3.0 * w * (1 - 1e-12)
        alpha_3_ok = dq_b / dt - ddq >= w * (1 - 1e-12)
        # dq_max: alpha_3 needs dq_b >= dt (ddq + w); under Euler a larger dq_max narrows the range by h/2 per rad/s
        dq_b_needed = np.maximum(dt * (ddq + w), dq_b)
        rng_then = rng - 2.0 * half_h * (dq_b_needed - dq_b)
        alpha_1_then = (rng_then - t2 * ddq) / (rng_then + t2 * ddq)
        dq_ok = third_ok & (ddq * alpha_1_then >= w * (1 - 1e-12))
        dq_needed = np.where(dq_ok, dq_b_needed + velocity_margin, np.nan)
        # range: alpha_1 needs R >= dt² ddq (ddq + w) / (ddq - w); the nominal range adds the narrowing
        rng_needed = t2 * ddq * (ddq + w) / (ddq - w)
        narrowing = nominal.q_range - bound.q_range
        q_ok = limited & third_ok & alpha_3_ok & (ddq > w)
        q_needed = np.where(q_ok, np.maximum(rng_needed, rng) + narrowing, np.nan)
    return AdmissibleLimits(low, high, dq_needed, q_needed)
