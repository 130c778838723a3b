"""The joint panel drawn beside each video frame: per joint, its position range and state.

Per joint a bar of the position range ``[q_min, q_max]`` (shown widened by 20 % each side, so an
overshoot is visible) with a marker at the current ``q``, below it a thin bar of ``|dq| / dq_max``
with a tick at 1, and the numbers ``q`` (rad or m) and ``dq``. A joint is drawn in
:data:`VIOLATION_RGB` when it is outside its position limits, above its velocity limit, or flagged
as having violated at a physics substep since the previous frame; else in :data:`OK_RGB`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from PIL import Image, ImageDraw, ImageFont

__all__ = ["OK_RGB", "VIOLATION_RGB", "PanelLimits", "PanelState", "draw_panel", "violating"]

#: Marker colours of a joint inside its limits and of a violating one (RGB).
OK_RGB = (40, 110, 220)
VIOLATION_RGB = (220, 20, 20)
_RANGE_RGB, _OUTSIDE_RGB, _TEXT_RGB, _BACKGROUND_RGB = (170, 200, 170), (235, 235, 235), (20, 20, 20), (255, 255, 255)
_MARGIN = 0.2  # the bar shows the range widened by this fraction on each side, so overshoot is visible


class PanelLimits(NamedTuple):
    """The limits the panel draws: ``names`` (n,), ``q_min``/``q_max`` (n,) rad or m, ``dq_max`` (n,)."""

    names: tuple[str, ...]
    q_min: np.ndarray
    q_max: np.ndarray
    dq_max: np.ndarray


class PanelState(NamedTuple):
    """One frame's state: ``q``/``dq`` (n,), ``substep_violation`` (bool (n,), since the last frame),
    ``time`` (s), ``violations`` (joint x substep count so far), ``label`` (title)."""

    q: np.ndarray
    dq: np.ndarray
    substep_violation: np.ndarray
    time: float
    violations: int | None
    label: str


def violating(limits: PanelLimits, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Bool ``(n,)``: joints outside ``[q_min, q_max]`` or with ``|dq| > dq_max``."""
    return (q < limits.q_min) | (q > limits.q_max) | (np.abs(dq) > limits.dq_max)


def draw_panel(limits: PanelLimits, state: PanelState, width: int, height: int) -> Image.Image:
    """The joint panel (``width`` x ``height`` pixels): title, one row per joint, violation count."""
    image = Image.new("RGB", (width, height), _BACKGROUND_RGB)
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=max(8, min(12, height // 22)))
    draw.text((4, 2), f"{state.label}  t = {state.time:.2f} s", fill=_TEXT_RGB, font=font)
    footer = 0 if state.violations is None else font.size + 6
    if state.violations is not None:
        colour = VIOLATION_RGB if state.violations else _TEXT_RGB
        draw.text((4, height - footer + 2), f"substep violations: {state.violations}", fill=colour, font=font)
    top, n = font.size + 6, len(limits.names)
    row = (height - top - footer) / n
    bad = violating(limits, state.q, state.dq) | state.substep_violation
    for j in range(n):
        _draw_joint(draw, font, limits, state, j, bool(bad[j]), (4, top + j * row, width - 5, row))
    return image


def _draw_joint(draw: ImageDraw.ImageDraw, font: ImageFont.FreeTypeFont, limits: PanelLimits, state: PanelState,
                j: int, bad: bool, box: tuple[float, float, float, float]) -> None:
    """Joint ``j``'s row in ``box = (x0, y, x1, row height)``: numbers, position bar, speed bar."""
    x0, y, x1, row = box
    colour = VIOLATION_RGB if bad else OK_RGB
    lo, hi, q, dq, dq_max = limits.q_min[j], limits.q_max[j], state.q[j], state.dq[j], limits.dq_max[j]
    text = f"{limits.names[j][:6]}  q {q:+.2f}  dq {dq:+.1f}"
    full = f"{limits.names[j][:6]}  q {q:+.2f} in [{lo:+.2f}, {hi:+.2f}]  dq {dq:+.1f} / {dq_max:.3g}"
    if font.getlength(full) <= x1 - x0:  # the limits' numbers too, where they fit
        text = full
    draw.text((x0, y), text, fill=VIOLATION_RGB if bad else _TEXT_RGB, font=font)
    bar_top, bar_h = y + font.size + 2, int(np.clip(row - font.size - 8, 4, 14))
    if np.isfinite(lo) and np.isfinite(hi):
        pad = _MARGIN * (hi - lo)
        scale = (x1 - x0) / (hi - lo + 2 * pad)
        left, right, marker = (x0 + (np.clip(v, lo - pad, hi + pad) - lo + pad) * scale for v in (lo, hi, q))
        draw.rectangle((x0, bar_top, x1, bar_top + bar_h), fill=_OUTSIDE_RGB)
        draw.rectangle((left, bar_top, right, bar_top + bar_h), fill=_RANGE_RGB, outline=_TEXT_RGB)
        draw.rectangle((marker - 2, bar_top - 2, marker + 2, bar_top + bar_h + 2), fill=colour)
    if np.isfinite(dq_max):  # |dq| / dq_max from the left, a tick at 1: past it is a violation
        y_v, span = bar_top + bar_h + 3, (x1 - x0) / (1 + _MARGIN)
        draw.rectangle((x0, y_v, x1, y_v + 2), fill=_OUTSIDE_RGB)
        draw.rectangle((x0, y_v, x0 + min(abs(dq) / dq_max, 1 + _MARGIN) * span, y_v + 2), fill=colour)
        draw.line((x0 + span, y_v - 1, x0 + span, y_v + 3), fill=_TEXT_RGB)
