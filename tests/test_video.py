"""Episode videos: frame counts and sizes of the written GIF, red where a joint violates, clear errors.

Rendering needs an OpenGL backend (``MUJOCO_GL``, see ``train.video.gl_backend``); without one the
rendering tests are skipped with the backend's error as the reason.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import envs
import train.ppo
from safe_joints import ParameterError
from train import evaluate, video
from train.video_panel import OK_RGB, VIOLATION_RGB, PanelLimits, PanelState, draw_panel

ENV = "SafeJoints/SingleJoint-v0"  # 50 steps of dt = 0.1 s per episode


@pytest.fixture(scope="module")
def backend() -> str:
    try:
        return video.gl_backend()[0]
    except video.RenderingError as exc:
        pytest.skip(f"no OpenGL backend for offscreen rendering: {exc}")


def frames_of(path) -> list[np.ndarray]:
    with Image.open(path) as gif:
        out = []
        for k in range(gif.n_frames):
            gif.seek(k)
            out.append(np.asarray(gif.convert("RGB")))
        return out


def reddish(rgb: np.ndarray) -> np.ndarray:
    """Pixels near VIOLATION_RGB (the GIF palette shifts colours a little)."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return (r > 170) & (g < 70) & (b < 70)


def monitored_env() -> gym.Env:
    env = gym.make(ENV)
    limits = env.unwrapped.joint_limits
    env = envs.DisturbanceWrapper(env, envs.make_disturbance("uniform", wbar=0.3 * limits.ddq_max))
    return envs.SubstepViolationMonitor(env)


def test_evaluate_video_writes_a_gif_of_the_evaluation_episodes(tmp_path, backend, capsys):
    run_dir = train.ppo.main(["--env", ENV, "--method", "none", "--timesteps", "64", "--seed", "0", "--out",
                              str(tmp_path), "--n-envs", "1", "--no-progress", "--quiet", "--ppo", "n_steps=64",
                              "--ppo", "batch_size=64", "--ppo", "n_epochs=1",
                              "--ppo", "policy_kwargs={net_arch: [8]}"])["run_dir"]
    path = tmp_path / "eval.gif"
    summary = evaluate.main([run_dir, "--episodes", "1", "--video", str(path), "--video-episodes", "2"])
    assert str(path) in summary["files"] and f"wrote {path}" in capsys.readouterr().out
    with Image.open(path) as gif:
        # each episode: its reset state, then one frame per step; one 240 x 240 render + a 240-wide panel
        assert gif.n_frames == 2 * (50 + 1) and gif.size == (480, 240)
        assert gif.info["duration"] == 100  # ms: real time, env dt = 0.1 s


def test_stride_and_side_by_side_views_set_frames_size_and_fps(tmp_path, backend):
    views = [video.View("a", monitored_env(), lambda obs: np.zeros(1, np.float32)),
             video.View("b", monitored_env(), lambda obs: np.ones(1, np.float32))]
    info = video.record_views(views, tmp_path / "two.gif", seed=3, size=64, panel_width=100, stride=3)
    assert info.frames == 1 + math.ceil(50 / 3) and info.size == (2 * (64 + 100), 64)
    assert info.fps == pytest.approx(1 / 0.3)
    with Image.open(info.path) as gif:
        assert gif.n_frames == info.frames and gif.size == info.size


def test_a_state_outside_the_limits_is_red_in_panel_and_render(tmp_path, backend):
    env = monitored_env()
    q_max = env.unwrapped.joint_limits.q_max
    zero = lambda obs: np.zeros(1, np.float32)  # noqa: E731
    outside = video.record_episodes(env, zero, tmp_path / "out.gif", seed=0, size=96,
                                    reset_options={"qpos": q_max + 0.4, "qvel": [0.0]})
    inside = video.record_episodes(env, zero, tmp_path / "in.gif", seed=0, size=96,
                                   reset_options={"qpos": q_max - 0.4, "qvel": [0.0]})
    first_out, first_in = frames_of(outside.path)[0], frames_of(inside.path)[0]
    render, panel = slice(0, 96), slice(96, None)
    assert reddish(first_out[:, panel]).sum() > 50 and reddish(first_out[:, render]).sum() > 20
    assert reddish(first_in).sum() == 0


def limits3() -> PanelLimits:
    return PanelLimits(("a", "b", "c"), np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]),
                       np.array([2.0, 2.0, 2.0]))


def state3(q, dq, flagged=(False, False, False)) -> PanelState:
    return PanelState(np.array(q, float), np.array(dq, float), np.array(flagged), 0.0, None, "test")


def red_rows(image: Image.Image) -> np.ndarray:
    """The rows (y) of pixels exactly VIOLATION_RGB."""
    return np.nonzero(np.all(np.asarray(image) == VIOLATION_RGB, axis=-1))[0]


@pytest.mark.parametrize("case", ["position", "velocity", "substep"])
def test_the_panel_marks_only_the_violating_joint_red(case):
    width, height = 240, 240
    inside = draw_panel(limits3(), state3([0.2, -0.5, 0.9], [0.0, 1.9, -1.0]), width, height)
    assert red_rows(inside).size == 0 and np.all(np.asarray(inside) == OK_RGB, axis=-1).sum() > 0
    if case == "position":
        state = state3([0.2, 1.05, 0.9], [0.0, 1.9, -1.0])
    elif case == "velocity":
        state = state3([0.2, -0.5, 0.9], [0.0, -2.1, -1.0])
    else:  # inside now, but the monitor saw joint b violate between frames
        state = state3([0.2, -0.5, 0.9], [0.0, 1.9, -1.0], flagged=(False, True, False))
    rows = red_rows(draw_panel(limits3(), state, width, height))
    # the title takes the first line (font size 240 // 22 = 10, 6 px spacing), then three equal rows
    top = 10 + 6
    row = (height - top) / 3
    assert rows.size > 20 and rows.min() >= top + row and rows.max() < top + 2 * row


def test_the_marker_sits_at_q_on_the_range_bar():
    image = np.asarray(draw_panel(limits3(), state3([-1.0, 0.0, 1.3], [0.0, 0.0, 0.0]), 240, 240))
    top, row = 16, (240 - 16) / 3
    for j, (q, colour) in enumerate([(-1.0, OK_RGB), (0.0, OK_RGB), (1.3, VIOLATION_RGB)]):
        band = image[int(top + j * row): int(top + (j + 1) * row)]
        # the marker: a 5 px wide column of its colour taller than any glyph
        columns = np.nonzero(np.all(band == colour, axis=-1).sum(axis=0) >= 12)[0]
        # the bar from x = 4 to 235 spans [-1.4, 1.4] (the range [-1, 1] widened by 20 % each side)
        assert columns.size == 5 and abs(columns.mean() - (4 + (q + 1.4) / 2.8 * 231)) <= 1.0


def test_bad_video_requests_raise_named_errors(tmp_path, monkeypatch):
    with pytest.raises(ParameterError, match=r"video path must end in \.gif or \.mp4\. Got: .*x\.avi"):
        video.write_video([np.zeros((8, 8, 3), np.uint8)], tmp_path / "x.avi", fps=10)
    with pytest.raises(ParameterError, match="frames must hold at least one frame. Got: none"):
        video.write_video([], tmp_path / "x.gif", fps=10)
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        with pytest.raises(video.RenderingError, match="an .mp4 video needs the imageio-ffmpeg package"):
            video.write_video([np.zeros((8, 8, 3), np.uint8)], tmp_path / "x.mp4", fps=10)
    env = monitored_env()
    with pytest.raises(ParameterError, match="stride must be an integer >= 1. Got: 0"):
        video.record_episodes(env, lambda obs: np.zeros(1, np.float32), tmp_path / "x.gif", stride=0)
    monkeypatch.setattr(video, "_backend_cache", {})
    monkeypatch.setenv("MUJOCO_GL", "wgl")
    with pytest.raises(video.RenderingError, match=r"MUJOCO_GL must be one of \['egl', 'osmesa', 'glfw'\].*'wgl'"):
        video.gl_backend()
