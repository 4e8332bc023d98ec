"""Control-sequence sampling (MPPI-style): the decision ``Z`` is ``u_0 .. u_{H-1}`` itself.

With :class:`~nmpc_gap.mpc.sampling.SamplingMPC`'s default policy, ``U_j = Z[:, j*nu:(j+1)*nu]``,
so uniform samples of :func:`control_sequence_space` are control sequences drawn uniformly from
``U^H`` (the box ``[low, high]`` at every step) and the applied control is ``u_0``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nmpc_gap.certify._validation import check_positive_int
from nmpc_gap.certify.spaces import Box

__all__ = ["control_sequence_space", "control_sequences"]


def control_sequence_space(low: Any, high: Any, horizon: int) -> Box:
    """The box ``[low, high]^horizon`` of control sequences, ``dz = horizon * nu``.

    Parameters
    ----------
    low, high : array_like (nu,)
        The control bounds ``U = [low, high]`` (``low < high``).
    horizon : int
        ``H``, the number of controls in a sequence.

    Examples
    --------
    >>> from nmpc_gap.mpc import control_sequence_space
    >>> control_sequence_space([-1.0, -0.5], [1.0, 0.5], horizon=3).dim
    6
    """
    h = check_positive_int("horizon", horizon)
    lo = np.atleast_1d(np.asarray(low, dtype=float))
    hi = np.atleast_1d(np.asarray(high, dtype=float))
    if lo.ndim != 1 or hi.shape != lo.shape:
        raise ValueError(
            f"low and high must be 1-D control bounds of the same shape (nu,), got shapes "
            f"{lo.shape} and {hi.shape}"
        )
    return Box(np.tile(lo, h), np.tile(hi, h))


def control_sequences(Z: Any, horizon: int) -> np.ndarray:
    """Decisions ``Z`` (n, horizon * nu) as control sequences ``(n, horizon, nu)`` (a view).

    For costs on the controls, e.g. the effort ``(control_sequences(Z, H) ** 2).sum((1, 2))``.
    """
    z = np.asarray(Z)
    h = check_positive_int("horizon", horizon)
    if z.ndim != 2 or z.shape[1] % h:
        raise ValueError(f"Z must have shape (n, horizon * nu) with horizon {h}, got {z.shape}")
    return z.reshape(z.shape[0], h, z.shape[1] // h)
