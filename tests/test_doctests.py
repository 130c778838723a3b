"""The examples in the wrappers' docstrings run and print what they show."""

from __future__ import annotations

import doctest
import importlib
import warnings

import pytest

MODULES = ["safe_joints.core.limits", "safe_joints.gym.wrapper", "envs.disturbance_wrapper", "envs.monitor",
           "envs.stress_wrappers", "envs.residual"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gymnasium's advice on envs (stderr; doctest compares stdout)
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0
