"""Cost of one video frame: MuJoCo render (with and without shadows) and the joint panel.

Renders SafeJoints/ArmReach-v0 at its reset state through ``train.video``'s offscreen renderer,
alternating the settings so that load changes on a shared machine hit both alike, and prints the
mean time per frame of each, and the OpenGL backend and renderer used.

    python benchmarks/bench_video.py                  # 240 x 240, 20 frames per setting, 2 rounds
    python benchmarks/bench_video.py --size 480 --frames 10
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402, F401  (registers the env)
from train.video import OffscreenRenderer, gl_backend, panel_limits  # noqa: E402
from train.video_panel import PanelState, draw_panel  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=240, help="render width = height, pixels")
    p.add_argument("--frames", type=int, default=20, help="frames per setting and round")
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    backend, _ = gl_backend()
    env = envs.SubstepViolationMonitor(gym.make("SafeJoints/ArmReach-v0"))
    env.reset(seed=0)
    shown = panel_limits(env)
    n = shown.selection.n
    state = PanelState(np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool), 0.0, 0, "bench")
    times: dict[str, list[float]] = {"render": [], "render, shadows": [], "panel": []}
    for _ in range(args.rounds):
        for name, shadows in (("render", False), ("render, shadows", True)):
            renderer = OffscreenRenderer(env, args.size, args.size, shadows)
            if not times["render"]:
                from OpenGL import GL

                print(f"MUJOCO_GL backend {backend}: {GL.glGetString(GL.GL_RENDERER).decode()}")
            renderer.render()  # first frame uploads the model: not timed
            start = time.perf_counter()
            for _ in range(args.frames):
                renderer.render()
            times[name].append((time.perf_counter() - start) / args.frames)
            renderer.close()
        start = time.perf_counter()
        for _ in range(args.frames):
            draw_panel(shown.limits, state, args.size, args.size)
        times["panel"].append((time.perf_counter() - start) / args.frames)
    print(f"ArmReach-v0, {args.size} x {args.size}, {args.frames} frames x {args.rounds} rounds, ms per frame:")
    for name, values in times.items():
        print(f"  {name:<16} {1e3 * np.mean(values):7.1f}  (rounds: {', '.join(f'{1e3 * v:.1f}' for v in values)})")
    print(f"  shadows / no shadows: {np.mean(times['render, shadows']) / np.mean(times['render']):.1f}x")
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
