"""Environment-test setup: a non-interactive matplotlib backend, so no test opens a window."""

from __future__ import annotations

import os
import sys

os.environ["MPLBACKEND"] = "Agg"
if "matplotlib" in sys.modules:  # imported earlier in the session: switch it as well
    import matplotlib

    matplotlib.use("Agg")
