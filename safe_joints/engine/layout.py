"""Byte offsets of MuJoCo's struct fields, computed from the field lists MuJoCo ships.

``mujoco.introspect`` describes every field of ``mjData``, ``mjModel``, ``mjOption``, ... in
declaration order with its C type, generated from the same headers the library was built from; the
offsets follow from the C layout rules of the x86-64 / AArch64 ABIs (every member at a multiple of
its alignment, a struct aligned to its most aligned member and padded to a multiple of that). The
compiled loop needs four ``mjData`` fields (:func:`mjdata_offsets`); the struct probe in
:mod:`safe_joints.engine.mjlib` checks them against live data, and a type this module does not know
gives None (the caller falls back to the probe, then to the Python path).
"""

from __future__ import annotations

from functools import cache
from typing import Any, NamedTuple

__all__ = ["MjDataOffsets", "mjdata_offsets", "struct_offsets"]

# (size, alignment) in bytes of the scalar types MuJoCo's structs use (mjtNum: double, the bindings'
# build; mjtBool: C _Bool; mjtSize: int64_t; enums are int).
_SCALARS = {
    "char": (1, 1), "unsigned char": (1, 1), "mjtByte": (1, 1), "mjtBool": (1, 1), "_Bool": (1, 1),
    "short": (2, 2), "int": (4, 4), "unsigned int": (4, 4), "float": (4, 4),
    "double": (8, 8), "mjtNum": (8, 8), "mjtSize": (8, 8), "size_t": (8, 8), "uintptr_t": (8, 8),
    "int64_t": (8, 8), "uint64_t": (8, 8), "long": (8, 8), "unsigned long": (8, 8),
}
_POINTER = (8, 8)


class MjDataOffsets(NamedTuple):
    """Byte offsets in ``mjData`` of what the compiled substep loop reads."""

    nefc: int  # int: constraint rows
    nisland: int  # int: constraint islands
    dof_island: int  # int*: island of each dof (-1: none)
    time: int  # mjtNum: simulation time (the probe's anchor)


def _structs() -> dict[str, Any]:
    from mujoco.introspect import structs  # part of the wheel; imported only when offsets are asked for

    return structs.STRUCTS


def _size_align(decl: Any, structs: dict[str, Any]) -> tuple[int, int] | None:
    """``(size, alignment)`` of a type or anonymous struct/union declaration, None if unknown."""
    kind = type(decl).__name__
    if kind == "PointerType":
        return _POINTER
    if kind == "ArrayType":
        inner = _size_align(decl.inner_type, structs)
        if inner is None:
            return None
        count = 1
        for extent in decl.extents:
            count *= int(extent)
        return inner[0] * count, inner[1]
    if kind == "ValueType":
        name = decl.name
        if name in _SCALARS:
            return _SCALARS[name]
        if name.startswith("mjt") and name not in structs:  # an enum
            return 4, 4
        if name in structs:
            layout = _layout(name)
            return None if layout is None else (layout[1], layout[2])
        return None
    if kind in ("AnonymousStructDecl", "AnonymousUnionDecl"):
        fields = _fields_layout(decl.fields, structs, union=kind == "AnonymousUnionDecl")
        return None if fields is None else (fields[1], fields[2])
    return None


def _fields_layout(fields: Any, structs: dict[str, Any], union: bool = False) -> tuple[dict, int, int] | None:
    """``({name: offset}, size, alignment)`` of a field list laid out as C does."""
    offsets: dict[str, int] = {}
    at, align, size = 0, 1, 0
    for field in fields:
        decl = field.type if hasattr(field, "type") else field  # anonymous members are declarations
        sa = _size_align(decl, structs)
        if sa is None:
            return None
        fsize, falign = sa
        align = max(align, falign)
        start = 0 if union else -(-at // falign) * falign
        name = getattr(field, "name", None)
        if name:
            offsets[name] = start
        if union:
            size = max(size, fsize)
        else:
            at = start + fsize
    size = size if union else at
    return offsets, -(-size // align) * align, align


@cache
def _layout(name: str) -> tuple[dict, int, int] | None:
    structs = _structs()
    decl = structs.get(name)
    return None if decl is None else _fields_layout(decl.fields, structs)


def struct_offsets(name: str) -> dict[str, int] | None:
    """``{field: byte offset}`` of the MuJoCo struct ``name`` (e.g. ``"mjData"``), None if a field's type
    is unknown here."""
    try:
        layout = _layout(name)
    except Exception:  # an introspect module of another shape: the caller falls back to its probe
        return None
    return None if layout is None else dict(layout[0])


def mjdata_offsets() -> MjDataOffsets | None:
    """The ``mjData`` offsets of :class:`MjDataOffsets`, or None."""
    fields = struct_offsets("mjData")
    if fields is None or any(k not in fields for k in MjDataOffsets._fields):
        return None
    return MjDataOffsets(*(fields[k] for k in MjDataOffsets._fields))
