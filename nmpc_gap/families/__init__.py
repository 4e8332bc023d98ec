"""Problem families shipped with the package, for certifying controllers beyond the arena.

Each is a family in the sense of :mod:`nmpc_gap.mpc.family` (``name``, ``identity()``,
``configuration()``, ``sample(rng)`` returning a :class:`~nmpc_gap.SamplingMPC` step problem)
and builds the controller it certifies with ``controller(n_samples)``:

* :class:`BicycleCorridor` (:mod:`.bicycle`): a kinematic bicycle in a corridor with moving
  circular obstacles, control-sequence decisions;
* :class:`DoubleIntegratorObstacles` (:mod:`.double_integrator`): a double integrator reaching
  a point around circular obstacles, a waypoint tracked by a PD law;
* :class:`Doorway` (:mod:`.doorway`) and :class:`KinkedCorridor` (:mod:`.kinked_corridor`): the
  README's unicycle through a narrow door / along a narrow corridor with a kink, narrow optima
  in 16 dimensions that test a reference (issue 24).

The models are those of ``examples/`` (which import them from here).

Example::

    from nmpc_gap.calibration import calibrate
    from nmpc_gap.families import BicycleCorridor
    cert = calibrate(459, 300, 0.01, family=BicycleCorridor(), workers=2)
"""

from __future__ import annotations

from nmpc_gap.families.bicycle import BicycleCorridor
from nmpc_gap.families.doorway import Doorway
from nmpc_gap.families.double_integrator import DoubleIntegratorObstacles
from nmpc_gap.families.kinked_corridor import KinkedCorridor

__all__ = ["BicycleCorridor", "DoubleIntegratorObstacles", "Doorway", "KinkedCorridor"]
