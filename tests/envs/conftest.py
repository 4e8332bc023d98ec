"""Environment-test setup: a non-interactive matplotlib backend, so no test opens a window, and
the ``no_warnings`` fixture (every warning an error) for Gymnasium's ``check_env``."""

from __future__ import annotations

import os
import sys
import warnings

import pytest

os.environ["MPLBACKEND"] = "Agg"
if "matplotlib" in sys.modules:  # imported earlier in the session: switch it as well
    import matplotlib

    matplotlib.use("Agg")


# the one check_env warning we accept: the action space is in physical units (m/s, rad/s)
ACTION_SPACE_WARNING = r".*For Box action spaces, we recommend using a symmetric and normalized"


@pytest.fixture
def no_warnings():
    """Every warning is an error, except the physical-units action-space recommendation."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=ACTION_SPACE_WARNING)
        yield
