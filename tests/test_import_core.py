"""The math core imports in a process where MuJoCo and Gymnasium cannot be imported."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_BLOCKER = textwrap.dedent("""
    import importlib.abc, sys

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("mujoco", "gymnasium"):
                raise ModuleNotFoundError(f"No module named {name!r} (blocked)")
            return None

    sys.meta_path.insert(0, Block())
""")


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _BLOCKER + textwrap.dedent(code)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def test_math_core_imports_and_computes_without_mujoco_or_gymnasium():
    result = _run("""
        import numpy as np
        from safe_joints import JointLimits, acc_bounds, is_viable, max_wbar
        lim = JointLimits(q_min=[-1.0], q_max=[1.0], dq_max=[2.0], ddq_max=[10.0])
        lo, hi = acc_bounds([0.0], [0.0], lim, dt=0.01, wbar=1.0)
        assert lo[0] < 0 < hi[0], (lo, hi)
        assert bool(is_viable([0.0], [0.0], lim, 1.0)) and max_wbar(lim, 0.01)[0] > 1.0
        assert "mujoco" not in sys.modules and "gymnasium" not in sys.modules
        print("ok")
    """)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


def test_mujoco_side_fails_only_when_used():
    result = _run("""
        import safe_joints
        try:
            safe_joints.SafeJointsWrapper
        except ModuleNotFoundError as exc:
            print("blocked:", exc.name)
    """)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("blocked:")


def test_lazy_names_resolve_to_the_defining_modules():
    import safe_joints
    from safe_joints.engine import substeps
    from safe_joints.gym import wrapper

    assert safe_joints.SafeJointsWrapper is wrapper.SafeJointsWrapper
    assert safe_joints.SubstepLoop is substeps.SubstepLoop
    assert set(safe_joints.__all__) <= set(dir(safe_joints))
    missing = [name for name in safe_joints.__all__ if getattr(safe_joints, name, None) is None]
    assert missing == []
