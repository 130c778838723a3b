"""The same seeded ArmReach-v0 episodes without a safety layer (``none``) and with ``SafeJointsWrapper``
(``robust``), side by side in one GIF, under the same uniform disturbance ``|w| <= wbar_fraction ddq_max``.

Without trained runs both sides follow one scripted law, a critically damped PD law towards the
episode's raw target (a third of whose coordinates lie beyond a limit), ``a = kp (q* - q) - kd dq``,
``kd = 2 sqrt(kp)``: ``none`` realises it as torques by inverse dynamics (clipped to the motors'
range), ``robust`` sends it as an acceleration (a fraction of ``ddq_max``) through the wrapper, which
projects it into its bounds. So ``none`` presses past the limits (red) and ``robust`` stops at them.
``--none-run`` / ``--robust-run`` replace the scripted law with trained PPO policies (their env
stack from ``config.json``, applied disturbance from ``--wbar-fraction``). The GIF is written as
``<--out>/armreach_none_vs_robust.gif`` (default ``runs/video``).

    safe-joints video --shadows                       # runs/video/armreach_none_vs_robust.gif
    safe-joints video --shadows --out docs/figures    # the figure of the README
    safe-joints video --out runs/cmp --episodes 2 --seed 7
    safe-joints video --none-run runs/ArmReach-v0_ppo_none_wbarfrac0.33_uniform_s0 \\
        --robust-run runs/ArmReach-v0_ppo_robust_wbarfrac0.33_uniform_s0 --out runs/trained
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import mujoco
import numpy as np

import envs
from envs.disturbance_base import refuse_renamed
from safe_joints import SafeJointsWrapper

from .cli import add_out, add_wbar_fraction, cli, out_file, parser
from .video import VideoInfo, View, find_monitor, record_views

__all__ = ["ENV_ID", "Comparison", "compare_video", "main", "pd_acceleration_policy", "pd_torque_policy",
           "scripted_env"]

ENV_ID = "SafeJoints/ArmReach-v0"
#: closer than the env's default view, so the arm fills a small frame
FILE = "armreach_none_vs_robust.gif"
CAMERA = {"distance": 1.8, "elevation": -15.0, "azimuth": 135.0, "lookat": [0.1, 0.0, 0.3]}


class Comparison(NamedTuple):
    """``video`` (what was written) and ``violations``: label -> joint x substep violations counted by
    each side's ``SubstepViolationMonitor`` over the recorded episodes."""

    video: VideoInfo
    violations: dict[str, int]


def scripted_env(method: str, wbar_fraction: float) -> gym.Env:
    """ArmReach-v0 with a uniform disturbance ``|w| <= wbar_fraction * ddq_max`` (rad/s²), the wrapper when
    ``method != "none"``,
    and a ``SubstepViolationMonitor`` outside (the panel's limits and counts)."""
    env = gym.make(ENV_ID)
    limits = env.unwrapped.joint_limits
    wbar = wbar_fraction * limits.ddq_max
    env = envs.DisturbanceWrapper(env, envs.make_disturbance("uniform", wbar=wbar))
    if method != "none":
        env = SafeJointsWrapper(env, wbar=wbar, method=method)
    return envs.SubstepViolationMonitor(env)


def _pd(base: Any, kp: float) -> np.ndarray:
    """The PD acceleration towards the raw target, rad/s², ``(n,)``."""
    return kp * (base.target - base.joint_positions) - 2.0 * np.sqrt(kp) * base.joint_velocities


def pd_acceleration_policy(env: gym.Env, kp: float):
    """``obs -> action`` for the wrapper's acceleration actions (fractions of ``ddq_max`` in [-1, 1])."""
    base = env.unwrapped
    ddq_max = base.joint_limits.ddq_max
    return lambda obs: np.clip(_pd(base, kp) / ddq_max, -1.0, 1.0).astype(np.float32)


def pd_torque_policy(env: gym.Env, kp: float):
    """``obs -> action``: the PD acceleration as motor torques, ``M a + bias - passive`` (N m)."""
    base = env.unwrapped
    m, d = base.model, base.data
    mass = np.zeros((m.nv, m.nv))

    def act(obs: Any) -> np.ndarray:
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, mass)
        # Euler integrates joint damping implicitly: the realised acceleration sees M + h D
        tau = (mass + np.diag(m.opt.timestep * m.dof_damping)) @ _pd(base, kp) + d.qfrc_bias - d.qfrc_passive
        return np.clip(tau, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]).astype(np.float32)

    return act


def _trained_view(label: str, run_dir: str, wbar_fraction: float) -> View:
    from stable_baselines3 import PPO

    from .config import TrainConfig
    from .make import make_env

    cfg = TrainConfig.from_run(Path(run_dir))
    env = make_env(cfg, disturbance="uniform", wbar_fraction=wbar_fraction, sb3_monitor=False)
    return View(label, env, PPO.load(Path(run_dir) / "model.zip", device="cpu"))


def compare_video(path: str | Path, *, episodes: int = 1, seed: int = 1000, wbar_fraction: float = 0.33,
                  kp: float = 100.0, none_run: str | None = None, robust_run: str | None = None,
                  **kwargs: Any) -> Comparison:
    """Write the side-by-side video file ``path`` (module docstring); ``kwargs`` go to
    :func:`train.video.record_views`. ``alpha`` was renamed ``wbar_fraction`` (a ParameterError says so)."""
    refuse_renamed(kwargs)
    views = []
    for method, run_dir in (("none", none_run), ("robust", robust_run)):
        if run_dir is not None:
            views.append(_trained_view(f"{method} (trained)", run_dir, wbar_fraction))
            continue
        env = scripted_env(method, wbar_fraction)
        policy = pd_torque_policy(env, kp) if method == "none" else pd_acceleration_policy(env, kp)
        views.append(View(f"{method} (PD)", env, policy))
    try:
        video = record_views(views, path, episodes=episodes, seed=seed, **{"camera": CAMERA, **kwargs})
        return Comparison(video, {v.label: int(find_monitor(v.env).summary()["violations"]) for v in views})
    finally:
        for view in views:
            view.env.close()


def main(argv: list[str] | None = None) -> int:
    p = parser("video", __doc__)
    add_out(p, "runs/video", f"writes {FILE}")
    p.add_argument("--episodes", type=int, default=1, help="episodes recorded (default: %(default)s)")
    p.add_argument("--seed", type=int, default=1000, help="seed of the first episode (default: %(default)s)")
    add_wbar_fraction(p, "disturbance bound, fraction of ddq_max (default: 0.33)", default=0.33)
    p.add_argument("--kp", type=float, default=100.0, help="PD gain, 1/s² (default: %(default)s)")
    p.add_argument("--size", type=int, default=240, help="render width = height, pixels (default: %(default)s)")
    p.add_argument("--stride", type=int, default=2, help="a frame every N control steps (default: %(default)s)")
    p.add_argument("--shadows", action="store_true", help="render shadows (slower without a GPU)")
    p.add_argument("--none-run", help="a trained none run folder instead of the PD law")
    p.add_argument("--robust-run", help="a trained robust run folder instead of the PD law")
    args = p.parse_args(argv)
    info, violations = compare_video(out_file(args.out, FILE), episodes=args.episodes, seed=args.seed,
                                     wbar_fraction=args.wbar_fraction, kp=args.kp, none_run=args.none_run,
                                     robust_run=args.robust_run, size=args.size, stride=args.stride,
                                     shadows=args.shadows)
    print(f"wrote {info.path}: {info.frames} frames, {info.size[0]} x {info.size[1]} px, {info.fps:g} fps, "
          f"{info.path.stat().st_size / 1e6:.2f} MB")
    for label, count in violations.items():
        print(f"{label}: {count} violations (joint x substep)")
    return 0


if __name__ == "__main__":
    sys.exit(cli(main))
