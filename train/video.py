"""Render episodes of a Gymnasium MuJoCo env to a GIF or MP4, with the joint limits drawn beside the arm.

Each frame is an offscreen MuJoCo render of the env's model (its default camera) with a panel at
its right: per joint, a bar of the position range ``[q_min, q_max]`` with a marker at the current
``q``, a thin bar of ``|dq| / dq_max`` below it, and the numbers. A joint is drawn red
(:data:`VIOLATION_RGB`) when it is outside its position limits or above its velocity limit at the
frame, or when the ``SubstepViolationMonitor`` in the env stack saw it violate at a physics substep
since the previous frame (violations can start and end between two frames).

Rendering needs an OpenGL backend without a window: ``MUJOCO_GL=egl`` (GPU or Mesa's EGL) or
``osmesa`` (software); ``glfw`` needs a display. Without ``MUJOCO_GL`` they are tried in that order
(:func:`gl_backend`); none working raises :class:`RenderingError` naming ``MUJOCO_GL``.

GIFs are written with pillow; MP4 needs ``imageio-ffmpeg`` (not a dependency). Playback is in real
time: a frame every ``stride`` control steps, ``fps = 1 / (stride * env.dt)``.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

import envs
from envs.joint_selection import JointSelection, limits_of_selection
from safe_joints.errors import ParameterError, SafeJointsError

__all__ = ["OK_RGB", "VIOLATION_RGB", "PanelLimits", "PanelState", "RenderingError", "VideoInfo", "View",
           "draw_panel", "find_monitor", "gl_backend", "panel_limits", "record_episodes", "record_views", "write_video"]

#: Marker colours of a joint inside its limits and of a violating one (RGB).
OK_RGB = (40, 110, 220)
VIOLATION_RGB = (220, 20, 20)
_RANGE_RGB, _OUTSIDE_RGB, _TEXT_RGB, _BACKGROUND_RGB = (170, 200, 170), (235, 235, 235), (20, 20, 20), (255, 255, 255)
# links of joints inside / outside their limits (RGBA in [0, 1]); grey so that red means a violation only
_LINK_RGBA = {False: (0.55, 0.6, 0.68, 1.0), True: (0.86, 0.08, 0.08, 1.0)}
_BACKENDS = ("egl", "osmesa", "glfw")  # headless first; glfw opens a (hidden) window
_MARGIN = 0.2  # the bar shows the range widened by this fraction on each side, so overshoot is visible

Policy = Callable[[Any], Any]


class RenderingError(SafeJointsError):
    """No OpenGL backend renders offscreen here (``MUJOCO_GL``), or a video format is unavailable."""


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


class View(NamedTuple):
    """One env to show: ``label`` (panel title), ``env`` (a Gymnasium MuJoCo env, any wrappers), ``policy``
    (``obs -> action``, or an object with SB3's ``predict``)."""

    label: str
    env: Any
    policy: Any


class VideoInfo(NamedTuple):
    """What was written: ``path``, ``frames``, ``fps``, ``size`` (width, height) in pixels."""

    path: Path
    frames: int
    fps: float
    size: tuple[int, int]


_backend_cache: dict[str, Any] = {}


def gl_backend() -> tuple[str, type]:
    """``(name, GLContext class)`` of the first OpenGL backend that creates a context here.

    ``MUJOCO_GL`` (``egl``, ``osmesa`` or ``glfw``), when set, is the only one tried; otherwise
    egl, osmesa, glfw in turn. Raises :class:`RenderingError` listing why each failed.
    """
    if "backend" in _backend_cache:
        return _backend_cache["backend"]
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested and requested not in _BACKENDS:
        raise RenderingError(f"MUJOCO_GL must be one of {list(_BACKENDS)} for offscreen rendering. Got: {requested!r}")
    failures = []
    for name in [requested] if requested else _BACKENDS:
        try:
            cls = importlib.import_module(f"mujoco.{name}").GLContext
            probe = cls(16, 16)
            probe.make_current()
            probe.free()
        except Exception as exc:  # each backend fails its own way (ImportError, EGL/GLFW errors, ...)
            failures.append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        _backend_cache["backend"] = (name, cls)
        return name, cls
    raise RenderingError(
        "rendering needs an OpenGL backend: set MUJOCO_GL=egl (GPU or Mesa EGL), MUJOCO_GL=osmesa (software, "
        f"libOSMesa) or MUJOCO_GL=glfw (a display). Got: MUJOCO_GL={requested or '(unset)'}; "
        + "; ".join(failures))


class _Renderer:
    """Offscreen RGB renders of ``model`` through the camera ``env.unwrapped`` was configured with.

    Not ``mujoco.Renderer``: that one binds the backend chosen by ``MUJOCO_GL`` when ``mujoco`` was
    first imported (glfw when unset, which fails headless), whereas this one uses :func:`gl_backend`.
    """

    def __init__(self, env: Any, width: int, height: int) -> None:
        base = env.unwrapped
        self.model, self.data = base.model, base.data
        offscreen = self.model.vis.global_
        if width > offscreen.offwidth or height > offscreen.offheight:
            raise ParameterError(f"width x height must fit the model's offscreen buffer {offscreen.offwidth} x "
                                 f"{offscreen.offheight} (<visual><global offwidth offheight>). Got: {width} x {height}")
        _, cls = gl_backend()
        self.gl = cls(width, height)
        self.gl.make_current()
        self.scene = mujoco.MjvScene(self.model, maxgeom=1000)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(self.model, self.camera)
        config = getattr(getattr(base, "mujoco_renderer", None), "default_cam_config", None) or {}
        for key, value in config.items():  # gymnasium's default_camera_config: MjvCamera attributes
            if isinstance(value, np.ndarray):
                getattr(self.camera, key)[:] = value
            else:
                setattr(self.camera, key, value)
        self.context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.rgb = np.zeros((height, width, 3), dtype=np.uint8)

    def render(self, link_joints: np.ndarray | None = None, violating: np.ndarray | None = None) -> np.ndarray:
        """RGB ``(height, width, 3)``; with ``link_joints`` (joint ids ``(n,)``) the geoms of each joint's
        body are drawn grey, or red where ``violating`` (bool ``(n,)``)."""
        self.gl.make_current()
        mujoco.mjv_updateScene(self.model, self.data, self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        if link_joints is not None:
            colour = {int(self.model.jnt_bodyid[j]): _LINK_RGBA[bool(bad)] for j, bad in zip(link_joints, violating)}
            for k in range(self.scene.ngeom):  # recolour the scene only: the model's geom_rgba stays as it is
                geom = self.scene.geoms[k]
                if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                    rgba = colour.get(int(self.model.geom_bodyid[geom.objid]))
                    if rgba is not None:
                        geom.rgba[:] = rgba
        mujoco.mjr_render(self.rect, self.scene, self.context)
        mujoco.mjr_readPixels(self.rgb, None, self.rect, self.context)
        return np.flipud(self.rgb).copy()  # OpenGL's first row is the bottom one

    def close(self) -> None:
        self.gl.make_current()
        self.context.free()
        self.gl.free()


def panel_limits(env: Any) -> tuple[PanelLimits, JointSelection]:
    """The limits of the joints monitored by the env stack's ``SubstepViolationMonitor`` (else the
    actuated joints, with ``env.unwrapped.joint_limits.dq_max`` or no velocity limit)."""
    layer = find_monitor(env)
    if layer is not None:
        selection, dq_max = layer.selection, np.asarray(layer.dq_max, dtype=np.float64)
    else:
        selection = JointSelection.from_model(env.unwrapped.model)
        limits = limits_of_selection(env, selection)
        dq_max = np.full(selection.n, np.inf) if limits is None else np.asarray(limits.dq_max, dtype=np.float64)
    return PanelLimits(selection.names, selection.ranges[:, 0], selection.ranges[:, 1], dq_max), selection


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
    x0, x1 = 4, width - 5
    for j in range(n):
        y = top + j * row
        colour = VIOLATION_RGB if bad[j] else OK_RGB
        text = f"{limits.names[j][:6]}  q {state.q[j]:+.2f}  dq {state.dq[j]:+.1f}"
        draw.text((x0, y), text, fill=VIOLATION_RGB if bad[j] else _TEXT_RGB, font=font)
        bar_top, bar_h = y + font.size + 2, int(np.clip(row - font.size - 8, 4, 14))
        lo, hi = limits.q_min[j], limits.q_max[j]
        if np.isfinite(lo) and np.isfinite(hi):
            pad = _MARGIN * (hi - lo)
            scale = (x1 - x0) / (hi - lo + 2 * pad)

            def px(v: float) -> float:
                return x0 + (np.clip(v, lo - pad, hi + pad) - lo + pad) * scale

            draw.rectangle((x0, bar_top, x1, bar_top + bar_h), fill=_OUTSIDE_RGB)
            draw.rectangle((px(lo), bar_top, px(hi), bar_top + bar_h), fill=_RANGE_RGB, outline=_TEXT_RGB)
            m = px(state.q[j])
            draw.rectangle((m - 2, bar_top - 2, m + 2, bar_top + bar_h + 2), fill=colour)
        if np.isfinite(limits.dq_max[j]):  # |dq| / dq_max from the left; past the end is a violation
            speed = min(abs(state.dq[j]) / limits.dq_max[j], 1.0 + _MARGIN)
            y_v = bar_top + bar_h + 3
            draw.rectangle((x0, y_v, x1, y_v + 2), fill=_OUTSIDE_RGB)
            draw.rectangle((x0, y_v, x0 + speed / (1 + _MARGIN) * (x1 - x0), y_v + 2), fill=colour)
            tick = x0 + (x1 - x0) / (1 + _MARGIN)
            draw.line((tick, y_v - 1, tick, y_v + 3), fill=_TEXT_RGB)
    return image


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """``frames`` (RGB ``(h, w, 3)`` uint8) to ``path``: ``.gif`` (pillow) or ``.mp4`` (imageio-ffmpeg)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ParameterError(f"video path must end in .gif or .mp4. Got: {str(path)!r}")
    if not frames:
        raise ParameterError("frames must hold at least one frame. Got: none")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT) for f in frames]
        # GIF delays are in 1/100 s; pillow takes ms and rounds, so 1/fps may play slightly off
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0,
                       optimize=True)
        return path
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (imageio's ffmpeg plugin needs it)
    except ImportError as exc:
        raise RenderingError(f"an .mp4 video needs the imageio-ffmpeg package (pip install imageio-ffmpeg); write "
                             f".gif instead. Got: {str(path)!r} ({exc})") from exc
    with imageio.get_writer(path, fps=fps, macro_block_size=1) as writer:
        for frame in frames:
            writer.append_data(frame)
    return path


def _act(policy: Any, obs: Any) -> Any:
    if hasattr(policy, "predict"):  # a Stable-Baselines3 model
        return policy.predict(obs, deterministic=True)[0]
    return policy(obs)


def record_views(views: Sequence[View], path: str | Path, *, episodes: int = 1, seed: int | None = None,
                 size: int = 240, panel_width: int | None = None, stride: int = 1,
                 reset_options: dict[str, Any] | None = None) -> VideoInfo:
    """Run ``episodes`` episodes of every view in lockstep, each reset with the same seeds
    (``seed``, ``seed + 1``, ...), and write them side by side (left to right) to ``path``.

    ``size``: render width = height in pixels; ``panel_width``: default ``size``. A frame is taken
    after each reset and every ``stride`` steps; a view whose episode ended shows its last frame
    until all have. Returns :class:`VideoInfo`; the envs are left open.
    """
    for name, value, low in (("episodes", episodes, 1), ("size", size, 16), ("stride", stride, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ParameterError(f"{name} must be an integer >= {low}. Got: {value!r}")
    if not views:
        raise ParameterError("views must hold at least one View. Got: none")
    panel_width = size if panel_width is None else panel_width
    dts = {float(v.env.unwrapped.dt) for v in views}
    if len(dts) != 1:
        raise ParameterError(f"views must share one control period env.dt to play in lockstep. Got: {sorted(dts)}")
    fps = 1.0 / (stride * dts.pop())
    renderers = [_Renderer(v.env, size, size) for v in views]
    panels = [panel_limits(v.env) for v in views]
    frames: list[np.ndarray] = []
    try:
        for episode in range(episodes):
            obs, done, last = [], [False] * len(views), [None] * len(views)
            seen = [np.zeros(p[0].names.__len__(), dtype=bool) for p in panels]
            totals = [0 if find_monitor(v.env) is not None else None for v in views]
            for i, v in enumerate(views):
                o, info = v.env.reset(seed=None if seed is None else seed + episode, options=reset_options)
                obs.append(o)
                _fold(info, seen, totals, i)
            stale = [True] * len(views)  # stepped since its last frame
            step = 0
            while True:
                if step % stride == 0 or all(done):
                    for i, v in enumerate(views):
                        if stale[i]:
                            last[i] = _frame(renderers[i], panels[i], v, seen[i], totals[i], step, panel_width)
                            seen[i][:], stale[i] = False, False
                    frames.append(np.concatenate(last, axis=1))
                if all(done):
                    break
                step += 1
                for i, v in enumerate(views):
                    if done[i]:
                        continue
                    obs[i], _, terminated, truncated, info = v.env.step(_act(v.policy, obs[i]))
                    _fold(info, seen, totals, i)
                    done[i], stale[i] = bool(terminated or truncated), True
    finally:
        for r in renderers:
            r.close()
    write_video(frames, path, fps)
    height, width = frames[0].shape[:2]
    return VideoInfo(Path(path), len(frames), fps, (width, height))


def record_episodes(env: Any, policy: Any, path: str | Path, episodes: int = 1, *, seed: int | None = None,
                    label: str = "", **kwargs: Any) -> VideoInfo:
    """Render ``episodes`` episodes of ``policy`` on ``env`` to ``path`` (:func:`record_views` with one view)."""
    return record_views([View(label, env, policy)], path, episodes=episodes, seed=seed, **kwargs)


def find_monitor(env: Any) -> Any | None:
    """The ``envs.SubstepViolationMonitor`` in ``env``'s wrapper stack, or None."""
    while env is not None and not isinstance(env, envs.SubstepViolationMonitor):
        env = getattr(env, "env", None)
    return env


def _fold(info: dict[str, Any], seen: list[np.ndarray], totals: list[int | None], i: int) -> None:
    """Add the monitor's per-substep findings of a step (or reset) to view ``i``'s running marks."""
    monitor = info.get("monitor")
    if monitor is None:
        return
    seen[i] |= np.asarray(monitor["per_joint"]) > 0
    if totals[i] is not None:
        totals[i] += int(monitor["violations"])


def _frame(renderer: _Renderer, panel: tuple[PanelLimits, JointSelection], view: View, seen: np.ndarray,
           total: int | None, step: int, panel_width: int) -> np.ndarray:
    limits, selection = panel
    data = renderer.data
    state = PanelState(q=data.qpos[selection.qpos_ids].copy(), dq=data.qvel[selection.dof_ids].copy(),
                       substep_violation=seen.copy(), time=step * float(view.env.unwrapped.dt),
                       violations=total, label=view.label)
    image = renderer.render(selection.joint_ids, violating(limits, state.q, state.dq) | seen)
    side = np.asarray(draw_panel(limits, state, panel_width, image.shape[0]))
    return np.concatenate([image, side], axis=1)
