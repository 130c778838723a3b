"""Cost of one video frame: MuJoCo render (with and without shadows) and the joint panel.

Renders SafeJoints/ArmReach-v0 at its reset state through ``train.video``'s offscreen renderer,
alternating the settings so that load changes on a shared machine hit both alike, and prints the
mean time per frame of each, and the OpenGL backend and renderer used.

    python -m benchmarks.speed.bench_video                  # 240 x 240, 20 frames per setting, 2 rounds
    python -m benchmarks.speed.bench_video --size 480 --frames 10
    python -m benchmarks.speed.bench_video --out runs/bench     # + runs/bench/bench_video.json
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the env)
from benchmarks import harness
from train.video import OffscreenRenderer, gl_backend, panel_limits
from train.video_panel import PanelState, draw_panel

SCRIPT = "benchmarks.speed.bench_video"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=240, help="render width = height, pixels")
    p.add_argument("--frames", type=int, default=20, help="frames per setting and round")
    p.add_argument("--rounds", type=int, default=2)
    harness.add_out_argument(p)
    args = p.parse_args(argv)
    report = harness.Report(SCRIPT, argv)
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

                report.data["renderer"] = f"MUJOCO_GL backend {backend}: {GL.glGetString(GL.GL_RENDERER).decode()}"
                print(report.data["renderer"])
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
    for name, values in times.items():
        report.figure(name, 1e3 * np.mean(values), "ms per frame (mean over the rounds)")
    env.close()
    return report.finish(args.out)


if __name__ == "__main__":
    sys.exit(main())
