"""Small helpers shared by the test modules; they import neither MuJoCo nor the wrapper, so the
math-only tests can use them. The wrapped MuJoCo environments and the independent substep recount are
in ``wrapped_envs.py``, the brute-force references in ``bruteforce.py``, the servo arm models in
``servo_models.py``, the fixtures in ``conftest.py``. Nothing here imports a test module.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def esc(s: str) -> str:
    """``s`` as a regex that matches it literally (for ``pytest.raises(match=...)``)."""
    return re.escape(s)


def quiet_check_env(env) -> None:
    """Gymnasium's env checker, its warnings silenced (unbounded observation boxes, non-normalised torques)."""
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
