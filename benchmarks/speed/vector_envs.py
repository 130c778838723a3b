"""Vector envs of wrapped envs: seconds until the workers are ready, env steps/s by worker count, and the
violations an independent recorder counts inside every worker.

Three tables, for one env (default ``SafeJoints/ArmReach-v0``), each worker a fresh process (SB3
``SubprocVecEnv`` and Gymnasium ``AsyncVectorEnv``, both started by :func:`train.make.worker_start_method`:
forked from a forkserver that imported the libraries once), so each one loads the kernels from the
on-disk cache (the parent builds and steps one wrapped env first, which fills the cache when it is
empty; its seconds are printed):

* ``ready``: seconds from constructing the vector env of ``--ready-workers`` (8) wrapped workers to
  the end of its first step (reset included), once the forkserver runs (its start, once per process,
  is printed before: it imports the preloaded libraries, torch among them). Target: <= 5 s.
* ``throughput``: env steps per second summed over the workers (random actions), for 1, 2, 4, 8
  workers, the unwrapped env beside the wrapped one (the robust wrapper over ``envs.DisturbanceWrapper``'s
  uniform disturbance, ``|w| <= wbar``, ``wbar = --frac x max_wbar``). On a 2-core machine the figure
  stops growing at 2 workers.
* ``safety``: 8 workers, each with :mod:`benchmarks.safety.callback_recorder`'s recorder installed in
  the worker as MuJoCo's ``mjcb_control`` (a C function: it shares nothing with the wrapper, draws its
  own disturbance ``|w| <= wbar`` and checks the nominal limits at every substep). Target: 0 violating
  substeps in every worker. ::

    python -m benchmarks.speed.vector_envs
    python -m benchmarks.speed.vector_envs --steps 500 --safety-steps 2000 --out runs/bench   # + vector_envs.json
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
import warnings

import gymnasium as gym
import numpy as np

from benchmarks import harness

SCRIPT = "benchmarks.speed.vector_envs"


def _max_wbar(env_id: str, frac: float) -> np.ndarray:
    import envs  # noqa: F401, PLC0415 - registers SafeJoints/*
    from safe_joints import SafeJointsWrapper, max_wbar  # noqa: PLC0415

    probe = SafeJointsWrapper(gym.make(env_id))
    wbar = frac * max_wbar(probe.bound_limits, probe.dt)
    probe.close()
    return wbar


def make_worker(env_id: str, kind: str, frac: float, seed: int) -> gym.Env:
    """One worker's env: ``kind`` ``unwrapped``, ``wrapped`` (robust wrapper over a uniform disturbance)
    or ``recorded`` (robust wrapper, the recorder's disturbance and checks; :class:`Recorded`)."""
    warnings.filterwarnings("ignore")
    import envs  # noqa: PLC0415 - registers SafeJoints/*
    from safe_joints import SafeJointsWrapper  # noqa: PLC0415

    if kind == "unwrapped":
        return gym.make(env_id)
    if kind == "recorded":
        return Recorded(env_id, frac, seed)
    wbar = _max_wbar(env_id, frac)
    env = envs.DisturbanceWrapper(gym.make(env_id), {"type": "uniform", "wbar": wbar.tolist()})
    return SafeJointsWrapper(env, method="robust", wbar=wbar)


class Recorded(gym.Wrapper):
    """The robust wrapper with the independent recorder of :mod:`benchmarks.safety.callback_recorder`,
    installed in this process as MuJoCo's control callback; :meth:`counts` reports what it saw."""

    def __init__(self, env_id: str, frac: float, seed: int) -> None:
        from benchmarks.safety import callback_recorder as cr  # noqa: PLC0415

        self._recorders = cr.Recorders()
        env, self.recorder = cr.make_env(env_id, frac, self._recorders, seed)
        self._recorders.install(as_c_function=True)  # after the build: MuJoCo's compiler also calls it
        super().__init__(env)

    def reset(self, **kwargs):
        if self.recorder.substeps:
            self.recorder.check_state()  # the end state of the episode that ended
        out = self.env.reset(**kwargs)
        self.recorder.episode_start()
        return out

    def step(self, action):
        self.recorder.active = True
        try:
            return self.env.step(action)
        finally:
            self.recorder.active = False

    def counts(self) -> dict:
        """The recorder's counts so far (the current state checked too)."""
        self.recorder.check_state()
        r = self.recorder
        return {"substeps": r.substeps, "violating_substeps": r.violating_substeps, "calls": r.calls,
                "time_errors": r.time_errors}


def _vector(kind_of_vec: str, factories: list):
    from train.make import worker_start_method  # noqa: PLC0415

    if kind_of_vec == "subproc":
        from stable_baselines3.common.vec_env import SubprocVecEnv  # noqa: PLC0415

        return SubprocVecEnv(factories, start_method=worker_start_method())
    return gym.vector.AsyncVectorEnv(factories, context=worker_start_method())


def _reset(vec, kind_of_vec: str, seed: int):
    if kind_of_vec == "subproc":
        vec.seed(seed)
        return vec.reset()
    return vec.reset(seed=seed)[0]


def _run(kind_of_vec: str, env_id: str, kind: str, workers: int, steps: int, frac: float) -> dict:
    factories = [functools.partial(make_worker, env_id, kind, frac, seed) for seed in range(workers)]
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    vec = _vector(kind_of_vec, factories)
    try:
        _reset(vec, kind_of_vec, 0)
        single = vec.action_space.shape[-1]
        vec.step(rng.uniform(-1, 1, (workers, single)).astype(np.float32))
        ready = time.perf_counter() - t0
        t1 = time.perf_counter()
        for _ in range(steps):
            vec.step(rng.uniform(-1, 1, (workers, single)).astype(np.float32))
        seconds = time.perf_counter() - t1
        counts = None
        if kind == "recorded":
            counts = vec.env_method("counts") if kind_of_vec == "subproc" else list(vec.call("counts"))
    finally:
        vec.close()
    return {"ready_s": ready, "steps_per_s": workers * steps / seconds, "counts": counts}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="SafeJoints/ArmReach-v0", metavar="ID")
    parser.add_argument("--workers", default="1,2,4,8", help="worker counts of the throughput table")
    parser.add_argument("--ready-workers", type=int, default=8)
    parser.add_argument("--steps", type=int, default=1000, help="vector steps per throughput cell")
    parser.add_argument("--safety-steps", type=int, default=3000, help="vector steps of the safety run")
    parser.add_argument("--frac", type=float, default=0.5, help="wbar as a fraction of max_wbar (default 0.5)")
    harness.add_out_argument(parser)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore")
    report = harness.Report(SCRIPT, argv)
    t0 = time.perf_counter()
    warm = make_worker(args.env, "wrapped", args.frac, 0)
    warm.reset(seed=0)
    warm.step(np.zeros(warm.action_space.shape, np.float32))  # (the step's kernels load or compile at the first step)
    warm.close()
    print(f"# the parent built one wrapped {args.env} in {time.perf_counter() - t0:.1f} s (loads or fills the "
          f"kernel cache); workers start with the forkserver, train.make.WORKER_PRELOAD preloaded", flush=True)
    from train.make import worker_start_method  # noqa: PLC0415

    if worker_start_method() == "forkserver":  # its one-off start (the preload imports torch): timed apart
        import multiprocessing  # noqa: PLC0415

        t0 = time.perf_counter()
        probe = multiprocessing.get_context("forkserver").Process(target=int)  # forked once the preload is done
        probe.start()
        probe.join()
        report.figure("forkserver start s", time.perf_counter() - t0, "s")
        print(f"# the forkserver started in {time.perf_counter() - t0:.1f} s (once per process; the ready "
              "figures below exclude it)", flush=True)
    rows = []
    for vec_kind in ("subproc", "async"):
        r = _run(vec_kind, args.env, "wrapped", args.ready_workers, 1, args.frac)
        rows.append([vec_kind, args.ready_workers, r["ready_s"]])
        report.target(f"{vec_kind} {args.ready_workers} workers ready s", r["ready_s"], "<=", 5.0, "s", ".1f")
    report.table("ready", ["vec", "workers", "ready_s"], rows, ["", "", ".1f"])
    rows = []
    for vec_kind in ("subproc", "async"):
        for workers in (int(w) for w in args.workers.split(",")):
            cells = [_run(vec_kind, args.env, kind, workers, args.steps, args.frac)["steps_per_s"]
                     for kind in ("unwrapped", "wrapped")]
            rows.append([vec_kind, workers, *cells, cells[1] / cells[0]])
            print(f"# {vec_kind} {workers} workers: {cells[0]:.0f} / {cells[1]:.0f} steps/s", flush=True)
    report.table("throughput", ["vec", "workers", "unwrapped_steps_per_s", "wrapped_steps_per_s", "ratio"], rows,
                 ["", "", ".0f", ".0f", ".2f"])
    rows = []
    for vec_kind in ("subproc", "async"):
        r = _run(vec_kind, args.env, "recorded", args.ready_workers, args.safety_steps, args.frac)
        for worker, c in enumerate(r["counts"]):
            rows.append([vec_kind, worker, c["substeps"], c["violating_substeps"], c["time_errors"]])
    report.table("safety", ["vec", "worker", "substeps", "violating_substeps", "time_errors"], rows)
    report.target("violating substeps in any worker", max(row[3] for row in rows), "==", 0, "", "d")
    report.target("substeps recorded by the least-recording worker", min(row[2] for row in rows), ">=",
                  args.safety_steps, "", "d")
    return report.finish(args.out, check=True)


if __name__ == "__main__":
    sys.exit(main())
