"""Compiled inverse dynamics for the physics substeps (private).

MuJoCo's C functions are called through ctypes from numba-compiled code, so that a whole env step
of ``frame_skip`` substeps (``mj_step1`` → controls → ``mj_step2``) runs without returning to
Python. :func:`substep_controls` is the one implementation of "controls that realise the commanded
acceleration"; the Python hook path (:meth:`AccelerationController.apply`) and the compiled loop
(:func:`controlled_substeps`) both call it.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.extending import intrinsic


def _library() -> ctypes.CDLL:
    folder = os.path.dirname(mujoco.__file__)
    patterns = ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
    candidates = sorted(path for pattern in patterns for path in glob.glob(os.path.join(folder, pattern)))
    if not candidates:  # pragma: no cover - depends on the platform's wheel layout
        raise ImportError(f"the MuJoCo shared library must be next to the mujoco package. Got: none in {folder}")
    return ctypes.CDLL(candidates[0])


_LIB = _library()


def _function(name: str, nargs: int):
    f = getattr(_LIB, name)
    f.argtypes = [ctypes.c_size_t] * nargs  # pointers passed as integers (x86-64/arm64 ABI)
    f.restype = None
    return f


mj_step1 = _function("mj_step1", 2)
mj_step2 = _function("mj_step2", 2)
mj_mulM = _function("mj_mulM", 4)
mj_solveM = _function("mj_solveM", 5)
mj_invConstraint = _function("mj_invConstraint", 2)
mj_fwdActuation = _function("mj_fwdActuation", 2)
mj_fwdAcceleration = _function("mj_fwdAcceleration", 2)
mj_fwdConstraint = _function("mj_fwdConstraint", 2)

# No on-disk cache: functions that call MuJoCo through ctypes cannot be cached by numba.
_JIT = dict(cache=False, nogil=True, error_model="numpy")


@intrinsic
def _load_i32(typingctx, addr):
    """The int32 stored at address ``addr``."""
    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.IntType(32).as_pointer()))
    return types.int32(types.intp), codegen


@intrinsic
def _int32_pointer(typingctx, addr):
    """The int32* stored at address ``addr``."""
    def codegen(context, builder, signature, args):
        slot = builder.inttoptr(args[0], ir.IntType(32).as_pointer().as_pointer())
        return builder.load(slot)
    return types.CPointer(types.int32)(types.intp), codegen


def _find_offsets() -> tuple[int, int, int] | None:
    """Byte offsets in ``mjData`` of ``nefc``, ``nisland`` and the ``dof_island`` pointer.

    The compiled loop reads them to see, inside a substep, whether a controlled dof is in a
    constraint island. They are found on a probe model with a contact by searching the struct for
    known values, and verified; None (use the Python path) if anything does not match.
    """
    xml = """<mujoco><worldbody><geom type="plane" size="1 1 .1"/>
             <body pos="0 0 .09"><freejoint/><geom type="box" size=".1 .1 .1"/></body></worldbody></mujoco>"""
    try:
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        if data.nisland < 1 or data.nefc < 1:
            return None
        saved, sentinel = data.time, 123456.789012345
        data.time = sentinel
        pattern = np.float64(sentinel).tobytes()
        time_off, base = None, 0
        while time_off is None and base < (1 << 22):
            chunk = ctypes.string_at(data._address + base, 4096 + 8)
            i = chunk.find(pattern)
            while i != -1 and (base + i) % 8:
                i = chunk.find(pattern, i + 1)
            time_off = None if i == -1 else base + i
            base += 4096
        data.time = saved
        if time_off is None:
            return None
        head = np.frombuffer(ctypes.string_at(data._address + time_off - 256, 256), dtype=np.int32)
        signature = np.array([data.ncon, data.ne, data.nf, data.nl, data.nefc], dtype=np.int32)
        hits = [k for k in range(len(head) - 5) if (head[k:k + 5] == signature).all()]
        if len(hits) != 1:
            return None
        nefc_off = time_off - 256 + 4 * (hits[0] + 4)
        nisland_off = nefc_off + 44
        if int(np.frombuffer(ctypes.string_at(data._address + nisland_off, 4), np.int32)[0]) != data.nisland:
            return None
        tail = np.frombuffer(ctypes.string_at(data._address + time_off, 1 << 16), dtype=np.uint64)
        ptr_hits = np.flatnonzero(tail == np.uint64(data.dof_island.ctypes.data))
        if len(ptr_hits) != 1:
            return None
        return nefc_off, nisland_off, time_off + 8 * int(ptr_hits[0])
    except Exception:  # pragma: no cover - any surprise means: use the Python path
        return None


OFFSETS = _find_offsets()

from ._impact import keep_accelerations_in_bounds  # noqa: E402  (needs the functions above)


@njit(**_JIT)
def _write_controls(dofs, acts, inv_gain, lo, hi, force, damped, bias, passive, qfrc_constraint, constrained, ctrl):
    saturated = False
    for i in range(dofs.shape[0]):
        dof = dofs[i]
        tau = force[dof] + damped[i] + bias[dof] - passive[dof]
        if constrained:
            tau -= qfrc_constraint[dof]
        c = tau * inv_gain[i]
        if c < lo[i]:
            c = lo[i]
            saturated = True
        elif c > hi[i]:
            c = hi[i]
            saturated = True
        ctrl[acts[i]] = c
    return saturated


@njit(**_JIT)
def substep_controls(mp, dp, accel, damped, damping, dofs, others, acts, inv_gain, lo, hi, bias, passive, force,
                     qacc, qfrc_constraint, qfrc_applied, work, bounds, island, ctrl, ctrl_sum):
    """Write the controls that give the selected dofs the acceleration ``accel[dofs]`` into ``ctrl``.

    ``mp``/``dp``: addresses of mjModel/mjData after the position and velocity stages;
    ``accel``: ``(nv,)`` commanded accelerations (zero off the selected dofs); ``damping``: the
    damping ``h d`` the integrator treats implicitly and ``damped = h d a``, on the selected dofs.
    The integrator realises ``a`` when ``tau = M a + h d a + bias - passive - qfrc_constraint``.
    Without a constraint on the selected dofs (their ``island`` is -1) ``qfrc_constraint = 0``.
    Otherwise it is the constraint force MuJoCo's soft constraints produce at the continuous-time
    acceleration ``a + M^-1 h d a`` (``mj_invConstraint``); the other dofs keep their last
    acceleration in that query, and when a constraint couples them to the selected dofs (same
    island, e.g. an arm pushing an object) one forward solve with the controls found refines them
    first. Controls are clipped to ``[lo, hi]``. When they clip under a constraint (an impact the
    actuators cannot cancel), :func:`safe_joints._impact.keep_accelerations_in_bounds` searches the controls whose
    accelerations leave ``bounds`` (``(2, n)``: lower, upper) least, starting from the clipped
    compensating and the plain free-space controls. ``work``: ``(4, nv)`` scratch. The controls
    are added to ``ctrl_sum``; returns whether any clipped.
    """
    n = dofs.shape[0]
    constrained = False
    coupled = False
    for i in range(n):
        isl = island[dofs[i]]
        if isl >= 0:
            constrained = True
            for o in others:
                if island[o] == isl:
                    coupled = True
    mj_mulM(mp, dp, force.ctypes.data, accel.ctypes.data)
    saturated = _write_controls(dofs, acts, inv_gain, lo, hi, force, damped, bias, passive, qfrc_constraint,
                                False, ctrl)
    if constrained:
        for r in range(2 if coupled else 1):
            if r == 1:  # coupled: a forward solve with the controls found gives the other dofs' accelerations
                mj_fwdActuation(mp, dp)
                mj_fwdAcceleration(mp, dp)
                mj_fwdConstraint(mp, dp)
            # the continuous-time acceleration the constraint solver sees: a + M^-1 (h d a)
            work[0, :] = 0.0
            for i in range(n):
                work[0, dofs[i]] = damped[i]
            mj_solveM(mp, dp, work[1].ctypes.data, work[0].ctypes.data, 1)
            for i in range(n):
                qacc[dofs[i]] = accel[dofs[i]] + work[1, dofs[i]]
            mj_invConstraint(mp, dp)
            saturated = _write_controls(dofs, acts, inv_gain, lo, hi, force, damped, bias, passive,
                                        qfrc_constraint, True, ctrl)
        if saturated:  # an impact the actuators cannot cancel: keep the accelerations inside the bounds
            compensating = np.empty(n)
            for i in range(n):
                compensating[i] = ctrl[acts[i]]
            _write_controls(dofs, acts, inv_gain, lo, hi, force, damped, bias, passive, qfrc_constraint, False, ctrl)
            free = np.empty(n)
            for i in range(n):
                free[i] = ctrl[acts[i]]
            keep_accelerations_in_bounds(mp, dp, dofs, acts, damping, lo, hi, qacc, qfrc_applied, work, bounds,
                                         ctrl, compensating, free)
    for i in range(n):
        ctrl_sum[i] += ctrl[acts[i]]
    return saturated


@njit(**_JIT)
def controlled_substeps(mp, dp, n_frames, accel, damped, damping, dofs, others, qadr, acts, inv_gain, lo, hi, qpos,
                        qvel, bias, passive, force, qacc, qfrc_constraint, qfrc_applied, work, bounds, offsets, ctrl,
                        ctrl_sum, q_log, dq_log, step_ctrl):
    """Run ``n_frames`` Euler/implicitfast substeps with :func:`substep_controls` inside each.

    Logs the selected joints' positions and velocities after every substep into ``q_log`` and
    ``dq_log`` (``(n_frames, n)``), writes the mean control of the step into
    ``step_ctrl[acts]`` (unless ``step_ctrl`` is empty); returns whether any control saturated.
    ``offsets``: :data:`OFFSETS` (where mjData keeps ``nisland`` and ``dof_island``).
    """
    n = dofs.shape[0]
    nv = qacc.shape[0]
    no_island = np.full(nv, -1, dtype=np.int32)
    saturated = False
    for k in range(n_frames):
        mj_step1(mp, dp)
        island = no_island
        if _load_i32(dp + offsets[1]) > 0:
            island = carray(_int32_pointer(dp + offsets[2]), (nv,))
        if substep_controls(mp, dp, accel, damped, damping, dofs, others, acts, inv_gain, lo, hi, bias, passive, force,
                            qacc, qfrc_constraint, qfrc_applied, work, bounds, island, ctrl, ctrl_sum):
            saturated = True
        mj_step2(mp, dp)
        for i in range(n):
            q_log[k, i] = qpos[qadr[i]]
            dq_log[k, i] = qvel[dofs[i]]
    if step_ctrl.shape[0] > 0:
        for i in range(n):
            step_ctrl[acts[i]] = ctrl_sum[i] / n_frames
    return saturated
