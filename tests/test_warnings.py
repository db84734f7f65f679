"""The pytest configuration turns the package's own warnings into errors (pyproject.toml,
[tool.pytest.ini_options] filterwarnings), and leaves other modules' warnings alone."""

import warnings

import numpy as np
import pytest


def _run_as(module_name, source):
    exec(compile(source, f"<{module_name}>", "exec"), {"__name__": module_name, "np": np})


@pytest.mark.parametrize("module", ["lrbo_lib", "lrbo_lib.robots", "lrbo_lib.sim.cell"])
def test_package_warnings_are_errors(module):
    with pytest.raises(RuntimeWarning, match="divide by zero"):
        _run_as(module, "np.ones(3) / np.zeros(3)")  # numpy's floating-point warning
    with pytest.raises(UserWarning, match="careful"):
        _run_as(module, "import warnings\nwarnings.warn('careful')")
    with pytest.raises(DeprecationWarning, match="old"):
        _run_as(module, "import warnings\nwarnings.warn('old', DeprecationWarning)")


def _action(category, module):
    """The action of the first active filter that matches (what ``warnings`` would do)."""
    for action, msg, cat, mod, _ in warnings.filters:
        if issubclass(category, cat) and (mod is None or mod.match(module)) and (
                msg is None or msg.match("x")):
            return action
    return warnings.defaultaction


@pytest.mark.parametrize("category", [RuntimeWarning, UserWarning, DeprecationWarning])
def test_other_modules_are_not_made_errors(category):
    assert _action(category, "lrbo_lib.detection.boxfit") == "error"
    assert _action(category, "numpy.linalg") != "error"
    assert _action(category, "scipy.spatial") != "error"
