"""Kernel status codes: one flag per failure kind, the index in the low bits, one decoder."""

from __future__ import annotations

import numpy as np
import pytest

from safe_joints import DisturbanceTooLargeError, JointLimits, StateError, acc_bounds
from safe_joints.core import joint_kernel
from safe_joints.core.bounds import _packed_limits
from safe_joints.core.status import INDEX_MASK, StepStatus, decode_status


def test_every_kind_is_one_bit_above_the_index_bits():
    kinds = [k for k in StepStatus if k is not StepStatus.OK]
    assert all(int(k) & INDEX_MASK == 0 and bin(int(k)).count("1") == 1 for k in kinds)
    assert len({int(k) for k in kinds}) == len(kinds)


@pytest.mark.parametrize("kind", [k for k in StepStatus if k is not StepStatus.OK])
@pytest.mark.parametrize("index", [0, 1, 6, 2**31])
def test_decode_returns_the_kind_and_the_index(kind, index):
    assert decode_status(int(kind) | index) == (kind, index)


def test_decode_of_zero_is_ok():
    assert decode_status(0) == (StepStatus.OK, 0)


def _batch_status(q, dq, wbar):
    lim = JointLimits(q_min=[-1.0] * 3, q_max=[1.0] * 3, dq_max=[2.0] * 3, ddq_max=[10.0] * 3)
    Q, DQ = np.atleast_2d(np.asarray(q, float)), np.atleast_2d(np.asarray(dq, float))
    out = np.empty((2,) + Q.shape)
    return joint_kernel.bounds_batch(Q, DQ, _packed_limits(lim, 0.01, "robust"), np.asarray(wbar, float), 0.01, 0,
                                     out, joint_kernel.NO_CODES)


def test_the_batch_kernel_names_the_first_bad_entry():
    assert decode_status(_batch_status([[0, 0, 0], [0, np.nan, 0]], np.zeros((2, 3)), [0.0])) == (
        StepStatus.Q_NOT_FINITE, 4)
    assert decode_status(_batch_status(np.zeros(3), [0, 0, np.inf], [0.0])) == (StepStatus.DQ_NOT_FINITE, 2)
    assert decode_status(_batch_status(np.zeros(3), np.zeros(3), [0.0, -1.0, 0.0])) == (
        StepStatus.WBAR_OUT_OF_RANGE, 1)
    assert _batch_status(np.zeros(3), np.zeros(3), [0.0]) == 0


def test_the_public_function_turns_codes_into_typed_errors():
    lim = JointLimits(q_min=[-1.0] * 2, q_max=[1.0] * 2, dq_max=[2.0] * 2, ddq_max=[10.0] * 2)
    with pytest.raises(StateError, match=r"q must be finite. Got: nan at index \(1,\)"):
        acc_bounds([0.0, np.nan], [0.0, 0.0], lim, dt=0.01)
    with pytest.raises(DisturbanceTooLargeError,
                       match=r"wbar must be at most max_wbar\(limits, dt\) = 3.33+ at joint 1"):
        acc_bounds([0.0, 0.0], [0.0, 0.0], lim, dt=0.01, wbar=[0.0, 1e9])
