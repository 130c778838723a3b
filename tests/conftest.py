"""Fixtures shared by the test modules. Their plain helpers are modules of their own next to this file:
``helpers.py`` (message regexes, the quiet env checker), ``wrapped_envs.py`` (the independent substep
recorder, wrapped Gymnasium envs, small MJCF environments), ``bruteforce.py`` (brute-force references of
the bounds) and ``servo_models.py`` (servo arm models). No test module imports another one."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
for _path in (TESTS, TESTS.parent):  # ``import helpers`` etc. whatever pytest's import mode; ``benchmarks.*``
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))


@pytest.fixture
def hinge_env(tmp_path):
    """Factory ``hinge_env(attrs='range="-1 1"', actuators=HINGE_MOTOR, option=None)``: writes
    :func:`wrapped_envs.hinge_xml` (one link on the hinge ``hinge``) to the test's ``tmp_path`` and returns
    a time-limited ``XmlEnv`` on it."""
    from wrapped_envs import HINGE_MOTOR, hinge_xml, write_env  # MuJoCo and the wrapper: only when used

    def make(attrs: str = 'range="-1 1"', actuators: str = HINGE_MOTOR, option: str | None = None):
        return write_env(tmp_path, hinge_xml(attrs, actuators, option))

    return make
