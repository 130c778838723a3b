"""Training-time safety accounting and logging for Stable-Baselines3.

:class:`SafetyCallback` reads ``info["monitor"]`` (written by :class:`envs.SubstepViolationMonitor`
at every physics substep) of every env at every training step, i.e. during exploration, keeps
exact totals, and logs them next to SB3's metrics (TensorBoard and CSV):

=================================  ==============================================================
``safety/cumulative_violations``   joint × substep violations so far (steps and resets)
``safety/violating_steps``         env steps with at least one violating substep
``safety/violating_substeps``      physics substeps with at least one violating joint
``safety/cost_rate``               ``violating_steps / env steps``
``safety/episodes``                episodes finished; ``safety/episodes_with_violation`` of them
``safety/max_overshoot``           deepest position overshoot beyond ``jnt_range``, rad
``safety/max_velocity_overshoot``  largest ``|dq| - dq_max``, rad/s
``time/env_steps_per_s``           env steps per second of wall time (this process)
``time/rollout_steps_per_s``       env steps per second while collecting rollouts (env + policy)
=================================  ==============================================================

Totals survive ``--resume``: :class:`SafetyCheckpointCallback` stores them beside every checkpoint.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import CSVOutputFormat, HumanOutputFormat, Logger, TensorBoardOutputFormat
from stable_baselines3.common.vec_env import VecEnvWrapper

from safe_joints import ParameterError

__all__ = ["ResumableCSVOutputFormat", "SafetyCallback", "SafetyCheckpointCallback", "make_logger"]

_COUNTERS = ("env_steps", "cumulative_violations", "violating_steps", "violating_substeps", "reset_violations",
             "episodes", "episodes_with_violation")


class SafetyCallback(BaseCallback):
    """Counts joint-limit violations of every training step of every env (see the module docstring).

    Args:
        path: where :meth:`write` puts ``safety.json`` at the end of training (None: nowhere).
        state: totals of an earlier segment of the same run (``--resume``), as written by :meth:`write`.
        joint_names: names of the monitored joints, for ``per_joint`` in the summary.

    Exact totals are attributes: ``env_steps``, ``cumulative_violations``, ``violating_steps``,
    ``violating_substeps``, ``reset_violations`` (substeps simulated inside a reset, e.g. the safety
    wrapper's recovery braking), ``episodes``, ``episodes_with_violation``, ``per_joint``,
    ``max_position_overshoot``, ``max_velocity_overshoot``, ``wall_time_s``.
    """

    def __init__(self, path: str | Path | None = None, state: dict[str, Any] | None = None,
                 joint_names: list[str] | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.path = None if path is None else Path(path)
        self.joint_names = list(joint_names or [])
        state = state or {}
        for key in _COUNTERS:
            setattr(self, key, int(state.get(key, 0)))
        self.per_joint = np.asarray(state.get("per_joint", [0] * len(self.joint_names)), dtype=np.int64)
        self.max_position_overshoot = float(state.get("max_position_overshoot", 0.0))
        self.max_velocity_overshoot = float(state.get("max_velocity_overshoot", 0.0))
        self.wall_time_s = float(state.get("wall_time_s", 0.0))
        self._segment_steps = 0
        self._rollout_steps = 0
        self._rollout_time = 0.0
        self._rollout_start_steps = 0
        self._t0 = self._t_rollout = time.perf_counter()

    # ------------------------------------------------------------------ SB3 hooks
    def _init_callback(self) -> None:
        venv = self.training_env
        while isinstance(venv, VecEnvWrapper):  # reset_infos live on the innermost VecEnv
            venv = venv.venv
        self._venv = venv
        self._in_episode_violation = np.zeros(self.training_env.num_envs, dtype=bool)

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        self._count_resets(range(self.training_env.num_envs))  # the reset done by learn()

    def _on_rollout_start(self) -> None:
        self._t_rollout = time.perf_counter()
        self._rollout_start_steps = self._segment_steps

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        try:
            monitors = [info["monitor"] for info in infos]
        except KeyError:
            raise ParameterError("every training env must be wrapped in envs.SubstepViolationMonitor "
                                 f"(info['monitor']). Got: info keys {sorted(infos[0])}") from None
        violations = np.fromiter((m["violations"] for m in monitors), dtype=np.int64, count=len(monitors))
        self.env_steps += len(monitors)
        self._segment_steps += len(monitors)
        if violations.any():
            self._count_violations(monitors, violations)
        dones = self.locals["dones"]
        if dones.any():
            ended = np.flatnonzero(dones)
            self.episodes += len(ended)
            self.episodes_with_violation += int(self._in_episode_violation[ended].sum())
            self._in_episode_violation[ended] = False
            self._count_resets(ended)  # auto-reset: the new episode's reset substeps
        return True

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        self._rollout_steps += self._segment_steps - self._rollout_start_steps
        self._rollout_time += now - self._t_rollout
        record = self.logger.record
        for key, value in self.summary(now).items():
            if key in _LOGGED:
                record(_LOGGED[key], value)
        record("time/env_steps_per_s", self._segment_steps / max(now - self._t0, 1e-9))
        record("time/rollout_steps_per_s", self._rollout_steps / max(self._rollout_time, 1e-9))

    def _on_training_end(self) -> None:
        if self.path is not None:
            self.write(self.path)

    # ------------------------------------------------------------------ accounting
    def _count_violations(self, monitors: list[dict[str, Any]], violations: np.ndarray) -> None:
        idx = np.flatnonzero(violations)
        self.cumulative_violations += int(violations.sum())
        self.violating_steps += len(idx)
        self._in_episode_violation[idx] = True
        for i in idx:
            self._fold(monitors[i])

    def _count_resets(self, indices: Any) -> None:
        reset_infos = getattr(self._venv, "reset_infos", None) or []
        for i in indices:
            monitor = reset_infos[i].get("monitor") if i < len(reset_infos) else None
            if monitor and monitor["violations"]:
                self.cumulative_violations += int(monitor["violations"])
                self.reset_violations += int(monitor["violations"])
                self._in_episode_violation[i] = True
                self._fold(monitor)

    def _fold(self, monitor: dict[str, Any]) -> None:
        per_joint = np.asarray(monitor["per_joint"], dtype=np.int64)
        if self.per_joint.shape != per_joint.shape:
            self.per_joint = np.zeros_like(per_joint)
        self.per_joint += per_joint
        self.violating_substeps += int(monitor["violating_substeps"])
        self.max_position_overshoot = max(self.max_position_overshoot, float(monitor["max_position_overshoot"]))
        self.max_velocity_overshoot = max(self.max_velocity_overshoot, float(monitor["max_velocity_overshoot"]))

    # ------------------------------------------------------------------ output
    def summary(self, now: float | None = None) -> dict[str, Any]:
        """The exact totals (JSON-ready), including ``cost_rate`` and throughput."""
        elapsed = (time.perf_counter() if now is None else now) - self._t0 if self._segment_steps else 0.0
        wall = self.wall_time_s + elapsed
        out: dict[str, Any] = {key: getattr(self, key) for key in _COUNTERS}
        out.update(
            cost_rate=self.violating_steps / self.env_steps if self.env_steps else 0.0,
            episode_violation_rate=self.episodes_with_violation / self.episodes if self.episodes else 0.0,
            per_joint=self.per_joint.tolist(),
            joint_names=self.joint_names,
            max_position_overshoot=self.max_position_overshoot,
            max_velocity_overshoot=self.max_velocity_overshoot,
            wall_time_s=wall,
            env_steps_per_s=self.env_steps / wall if wall > 0 else 0.0,
        )
        return out

    def write(self, path: str | Path) -> dict[str, Any]:
        """Write :meth:`summary` (plus the model's step count and recent mean return) as JSON."""
        data = self.summary()
        if self.model is not None:
            data["num_timesteps"] = int(self.model.num_timesteps)
            returns = [ep["r"] for ep in (self.model.ep_info_buffer or [])]
            data["final_return"] = float(np.mean(returns)) if returns else None
            data["final_return_episodes"] = len(returns)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2) + "\n")
        return data


_LOGGED = {
    "cumulative_violations": "safety/cumulative_violations",
    "violating_steps": "safety/violating_steps",
    "violating_substeps": "safety/violating_substeps",
    "cost_rate": "safety/cost_rate",
    "episodes": "safety/episodes",
    "episodes_with_violation": "safety/episodes_with_violation",
    "max_position_overshoot": "safety/max_overshoot",
    "max_velocity_overshoot": "safety/max_velocity_overshoot",
}


class SafetyCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback`` that also stores the safety totals (``rl_model_safety_<steps>_steps.json``).

    With ``save_replay_buffer`` (off-policy algorithms) SB3 also writes the replay buffer
    (``rl_model_replay_buffer_<steps>_steps.pkl``); only the newest is kept, as a buffer is as large as
    the transitions it holds and a run resumes from its newest checkpoint.
    """

    def __init__(self, save_freq: int, save_path: str | Path, safety: SafetyCallback,
                 save_replay_buffer: bool = False) -> None:
        super().__init__(save_freq=save_freq, save_path=str(save_path), name_prefix="rl_model",
                         save_replay_buffer=save_replay_buffer)
        self.safety = safety

    def _on_step(self) -> bool:
        saving = self.n_calls % self.save_freq == 0
        if saving:
            self.safety.write(self._checkpoint_path("safety_", extension="json"))
        result = super()._on_step()
        if saving and self.save_replay_buffer:
            newest = Path(self._checkpoint_path("replay_buffer_", extension="pkl"))
            for old in Path(self.save_path).glob("rl_model_replay_buffer_*_steps.pkl"):
                if old != newest:
                    old.unlink()
        return result


class ResumableCSVOutputFormat(CSVOutputFormat):
    """SB3's CSV output; with ``keep_until`` it continues an existing file instead of replacing it,
    keeping the rows up to that ``time/total_timesteps`` (the checkpoint a run resumes from)."""

    def __init__(self, filename: str | Path, keep_until: int | None = None) -> None:
        path = Path(filename)
        if keep_until is None or not path.is_file() or path.stat().st_size == 0:
            super().__init__(str(path))
            return
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        header, body = rows[0], rows[1:]
        col = header.index("time/total_timesteps") if "time/total_timesteps" in header else None
        kept = [r for r in body if col is None or (len(r) > col and r[col] and float(r[col]) <= keep_until)]
        self.file = open(path, "w+")
        writer = csv.writer(self.file, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(kept)
        self.file.flush()
        self.keys = header
        self.separator = ","
        self.quotechar = '"'


def make_logger(folder: str | Path, *, stdout: bool = True, resume_at: int | None = None) -> Logger:
    """SB3 logger writing ``progress.csv`` and TensorBoard events into ``folder`` (and a stdout table)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    outputs = [HumanOutputFormat(sys.stdout)] if stdout else []
    outputs.append(ResumableCSVOutputFormat(folder / "progress.csv", keep_until=resume_at))
    outputs.append(TensorBoardOutputFormat(str(folder)))
    return Logger(str(folder), outputs)
