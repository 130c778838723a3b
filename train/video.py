"""Render episodes of a Gymnasium MuJoCo env to a GIF or MP4, with the joint limits drawn beside the arm.

Each frame is an offscreen MuJoCo render of the env's model (its default camera) with the joint
panel of :mod:`train.video_panel` at its right. A joint is red, in the panel and as its link in
the render (the links are grey otherwise), when it is outside its position limits or above its
velocity limit at the frame, or when the ``SubstepViolationMonitor`` in the env stack saw it
violate at a physics substep since the previous frame (violations can start and end between two
frames). The panel's footer counts the monitor's violations (joint x substep) so far.

Rendering needs an OpenGL backend without a window: ``MUJOCO_GL=egl`` (GPU or Mesa's EGL) or
``osmesa`` (software); ``glfw`` needs a display. Without ``MUJOCO_GL`` they are tried in that order
(:func:`gl_backend`); none working raises :class:`RenderingError` naming ``MUJOCO_GL``.

GIFs are written with pillow; MP4 needs ``imageio-ffmpeg`` (not a dependency). Playback is in real
time: a frame every ``stride`` control steps, ``fps = 1 / (stride * env.dt)``.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np
from PIL import Image

import envs
from safe_joints import JointIndices, ParameterError, SafeJointsError, limits_of_selection

from .video_panel import PanelLimits, PanelState, draw_panel, violating

__all__ = ["OffscreenRenderer", "RenderingError", "ShownJoints", "VideoInfo", "View", "find_monitor", "gl_backend",
           "panel_limits", "record_episodes", "record_views", "write_video"]

# links of joints inside / outside their limits (RGBA in [0, 1]); grey so that red means a violation only
_LINK_RGBA = {False: (0.55, 0.6, 0.68, 1.0), True: (0.86, 0.08, 0.08, 1.0)}
_BACKENDS = ("egl", "osmesa", "glfw")  # headless first; glfw opens a (hidden) window


class RenderingError(SafeJointsError):
    """No OpenGL backend renders offscreen here (``MUJOCO_GL``), or a video format is unavailable."""


class View(NamedTuple):
    """One env to show: ``label`` (panel title), ``env`` (a Gymnasium MuJoCo env, any wrappers), ``policy``
    (``obs -> action``, or an object with SB3's ``predict``, then called with ``deterministic=True``)."""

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
            # a backend without a usable context may still "make current" without error (glfw with
            # no display only warns): MuJoCo's own render context is the test
            mujoco.MjrContext(mujoco.MjModel.from_xml_string("<mujoco/>"), mujoco.mjtFontScale.mjFONTSCALE_100).free()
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


class OffscreenRenderer:
    """Offscreen RGB renders of ``env.unwrapped``'s model and data through its default camera
    (``default_camera_config``, updated with ``camera``); ``close`` frees the GL context.

    Not ``mujoco.Renderer``: that one binds the backend chosen by ``MUJOCO_GL`` when ``mujoco`` was
    first imported (glfw when unset, which fails headless), whereas this one uses :func:`gl_backend`.
    """

    def __init__(self, env: Any, width: int, height: int, shadows: bool = False,
                 camera: dict[str, Any] | None = None) -> None:
        base = env.unwrapped
        self.model, self.data = base.model, base.data
        offscreen = self.model.vis.global_
        if width > offscreen.offwidth or height > offscreen.offheight:
            raise ParameterError(f"width x height must fit the model's offscreen buffer {offscreen.offwidth} x "
                                 f"{offscreen.offheight} (<visual><global offwidth offheight>). "
                                 f"Got: {width} x {height}")
        self.camera = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(self.model, self.camera)
        config = dict(getattr(getattr(base, "mujoco_renderer", None), "default_cam_config", None) or {})
        for key, value in {**config, **(camera or {})}.items():  # gymnasium's default_camera_config: MjvCamera
            if not hasattr(self.camera, key):
                raise ParameterError(f"camera keys must be MjvCamera attributes (distance, azimuth, elevation, "
                                     f"lookat, ...). Got: {key!r}")
            if isinstance(value, np.ndarray) or key == "lookat":
                getattr(self.camera, key)[:] = value
            else:
                setattr(self.camera, key, value)
        _, cls = gl_backend()
        self.gl = cls(width, height)
        self.gl.make_current()
        self.scene = mujoco.MjvScene(self.model, maxgeom=1000)
        # shadows take an extra pass per light: with software OpenGL (Mesa llvmpipe) they make a frame
        # about ten times slower (docs/notes/video.md), so they are off unless asked for
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self.option = mujoco.MjvOption()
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


class ShownJoints(NamedTuple):
    """The joints a view's panel shows: ``limits`` (drawn) and ``selection`` (where their state is)."""

    limits: PanelLimits
    selection: JointIndices


def panel_limits(env: Any) -> ShownJoints:
    """The limits of the joints monitored by the env stack's ``SubstepViolationMonitor`` (else the
    actuated joints, with ``env.unwrapped.joint_limits.dq_max`` or no velocity limit)."""
    layer = find_monitor(env)
    if layer is not None:
        selection, dq_max = layer.selection, np.asarray(layer.dq_max, dtype=np.float64)
    else:
        selection = JointIndices.from_model(env.unwrapped.model)
        limits = limits_of_selection(env, selection)
        dq_max = np.full(selection.n, np.inf) if limits is None else np.asarray(limits.dq_max, dtype=np.float64)
    return ShownJoints(PanelLimits(selection.names, selection.ranges[:, 0], selection.ranges[:, 1], dq_max), selection)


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
                 size: int = 240, panel_width: int | None = None, stride: int = 1, shadows: bool = False,
                 camera: dict[str, Any] | None = None, reset_options: dict[str, Any] | None = None) -> VideoInfo:
    """Run ``episodes`` episodes of every view in lockstep, each reset with the same seeds
    (``seed``, ``seed + 1``, ...), and write them side by side (left to right) to ``path``.

    ``size``: render width = height in pixels; ``panel_width``: default ``size``. A frame is taken
    after each reset and every ``stride`` steps; a view whose episode ended shows its last frame
    until all have. ``shadows``: render them (much slower without a GPU). ``camera``: ``MjvCamera``
    attributes replacing the env's ``default_camera_config`` ones. ``reset_options`` go to every
    ``env.reset``. Returns :class:`VideoInfo`; the envs are left open.
    """
    for name, value, low in (("episodes", episodes, 1), ("size", size, 16), ("stride", stride, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ParameterError(f"{name} must be an integer >= {low}. Got: {value!r}")
    if not views:
        raise ParameterError("views must hold at least one View. Got: none")
    panel_width = size if panel_width is None else panel_width
    if isinstance(panel_width, bool) or not isinstance(panel_width, int) or panel_width < 40:
        raise ParameterError(f"panel_width must be an integer >= 40 (pixels). Got: {panel_width!r}")
    dts = {float(v.env.unwrapped.dt) for v in views}
    if len(dts) != 1:
        raise ParameterError(f"views must share one control period env.dt to play in lockstep. Got: {sorted(dts)}")
    fps = 1.0 / (stride * dts.pop())
    panels = [panel_limits(v.env) for v in views]
    frames: list[np.ndarray] = []
    renderers: list[OffscreenRenderer] = []
    try:
        for v in views:
            renderers.append(OffscreenRenderer(v.env, size, size, shadows, camera))
        for episode in range(episodes):
            obs, done, last = [], [False] * len(views), [None] * len(views)
            seen = [np.zeros(p.selection.n, dtype=bool) for p in panels]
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


def _frame(renderer: OffscreenRenderer, panel: ShownJoints, view: View, seen: np.ndarray,
           total: int | None, step: int, panel_width: int) -> np.ndarray:
    limits, selection = panel.limits, panel.selection
    data = renderer.data
    state = PanelState(q=data.qpos[selection.qpos_ids].copy(), dq=data.qvel[selection.dof_ids].copy(),
                       substep_violation=seen.copy(), time=step * float(view.env.unwrapped.dt),
                       violations=total, label=view.label)
    image = renderer.render(selection.joint_ids, violating(limits, state.q, state.dq) | seen)
    side = np.asarray(draw_panel(limits, state, panel_width, image.shape[0]))
    return np.concatenate([image, side], axis=1)
