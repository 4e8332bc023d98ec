"""nmpc-gap: certified percentile (sampling) optimisation and nonlinear MPC.

Implements Akella & Ames, "Bounding Optimality Gaps for Non-Convex Optimization Problems:
Applications to Nonlinear Safety-Critical Systems": percentile optimisation with sample-size
arithmetic (Theorem 1), an optimality-gap bound by a second round of sampling (Theorem 2) and a
bound over repeated problems such as MPC steps (Theorem 3).

Subpackages, each with one job (arrows point down only)::

    commands, experiments, bench -> calibration -> envs -> arena -> mpc -> certify

- :mod:`nmpc_gap.certify` -- Theorems 1-3 and the other bounds (numpy + scipy.stats only);
- :mod:`nmpc_gap.mpc` -- the sampling MPC's solution record and calibration certificate;
- :mod:`nmpc_gap.arena` -- the paper's robot world and its waypoint MPC preset;
- :mod:`nmpc_gap.envs` -- the Gymnasium environment; :mod:`nmpc_gap.calibration` -- Theorem 3
  offline (CasADi reference optimum);
- :mod:`nmpc_gap.experiments`, :mod:`nmpc_gap.bench`, :mod:`nmpc_gap.commands` -- the paper's
  experiments, the speed benchmarks and the CLI.
"""

from __future__ import annotations

from nmpc_gap import arena as _arena
from nmpc_gap import certify as _certify
from nmpc_gap import mpc as _mpc
from nmpc_gap._version import __version__
from nmpc_gap.arena import *  # noqa: F403  (names listed in nmpc_gap.arena.__all__)
from nmpc_gap.certify import *  # noqa: F403  (names listed in nmpc_gap.certify.__all__)
from nmpc_gap.mpc import *  # noqa: F403  (names listed in nmpc_gap.mpc.__all__)

__all__ = ["__version__", *_certify.__all__, *_arena.__all__, *_mpc.__all__]
