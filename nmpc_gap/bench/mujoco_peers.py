"""Peer step rules of the MuJoCo arm family, for ``nmpc-gap bench mujoco`` / ``bench mpc``.

Every controller maps ``(state, params)`` to a control *sequence* ``z`` in the family's box
(the decision the certificate is about) and applies ``z``'s first control:

* :class:`OursStep`: the family's :class:`~nmpc_gap.SamplingMPC` (``N_p`` uniform sequences,
  the best by the augmented cost);
* :class:`PredictiveSamplingStep`: MuJoCo MPC's Predictive Sampling planner (Howell et al.
  2022): the nominal sequence plus ``N - 1`` Gaussian perturbations of it (clipped to the
  box), the best by the same augmented cost kept as the next nominal, shifted by one control
  (MJPC's "zero" spline: one knot per control);
* :class:`MPPIStep`: pytorch_mppi's ``MPPI`` (CPU torch), the same MuJoCo rollout as its
  dynamics (:meth:`~nmpc_gap.mujoco.MujocoRollout.step` on the batch of states) and the same
  augmented cost as its terminal cost (a violated constraint costs ``infeasible_cost``).
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

__all__ = ["OursStep", "PredictiveSamplingStep", "MPPIStep", "mppi_available"]


def mppi_available() -> bool:
    """pytorch_mppi and torch can be imported."""
    return (importlib.util.find_spec("pytorch_mppi") is not None
            and importlib.util.find_spec("torch") is not None)


class OursStep:
    """The family's certified controller."""

    name = "ours (SamplingMPC)"

    def __init__(self, family: Any, n_samples: int, seed: int) -> None:
        self.family, self.n, self.seed = family, n_samples, seed

    def reset(self, episode: int) -> None:
        self.mpc = self.family.controller(self.n, rng=np.random.default_rng([self.seed, episode]))

    def __call__(self, x: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        return self.mpc.solve(x, params=params).decision


class PredictiveSamplingStep:
    """MJPC's Predictive Sampling: best of the nominal and ``N - 1`` perturbations of it."""

    name = "Predictive Sampling (MJPC's rule)"

    def __init__(self, family: Any, n_samples: int, seed: int, sigma: float = 0.25) -> None:
        self.family, self.n, self.seed, self.sigma = family, n_samples, seed, sigma
        self.mpc = family.controller(n_samples)

    def reset(self, episode: int) -> None:
        self.rng = np.random.default_rng([self.seed, episode, 2])
        self.nominal: np.ndarray | None = None

    def __call__(self, x: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        prob = self.mpc.problem(x, params=params)
        low, high = prob.space.low, prob.space.high
        nom = np.zeros(prob.space.dim) if self.nominal is None else self.nominal
        noise = self.rng.normal(0.0, self.sigma * (high - low) / 2, (self.n - 1, nom.size))
        Z = np.vstack([nom[None, :], np.clip(nom + noise, low, high)])
        best = Z[int(np.argmin(prob.cost(Z)))]
        nu = self.family.rollout().nu
        self.nominal = np.concatenate([best[nu:], best[-nu:]])
        return best


class MPPIStep:
    """pytorch_mppi's MPPI over the same rollout and augmented cost."""

    name = "pytorch_mppi (MPPI)"

    def __init__(self, family: Any, n_samples: int, seed: int, sigma: float = 0.5,
                 lambda_: float = 0.05) -> None:
        import torch
        from pytorch_mppi import MPPI

        self.torch, self.MPPI = torch, MPPI
        self.family, self.n, self.seed = family, n_samples, seed
        self.sigma, self.lambda_ = sigma, lambda_
        self.mpc = family.controller(n_samples)
        self.rollout = family.rollout()
        self.params: dict[str, Any] = {}

    def _dynamics(self, state: Any, u: Any) -> Any:
        nxt = self.rollout.step(state.numpy(), u.numpy())
        return self.torch.from_numpy(nxt)

    def _terminal(self, states: Any, actions: Any) -> Any:
        S = states[0].numpy()  # (K, T, nx)
        K = S.shape[0]
        traj = np.concatenate([np.broadcast_to(self.x0, (K, 1, S.shape[2])), S], axis=1)
        Z = actions[0].numpy().reshape(K, -1)
        prob = self.mpc.problem(self.x0, params=self.params)
        m = prob.model
        raw = m.cost(prob.params, traj, Z)
        ok = np.ones(K, dtype=bool)
        for h in m.constraints:
            ok &= np.asarray(h(prob.params, traj, Z)).reshape(K, -1).min(axis=1) >= 0.0
        return self.torch.from_numpy(np.where(ok, raw, self.family.infeasible_cost))

    def reset(self, episode: int) -> None:
        torch = self.torch
        torch.manual_seed(hash((self.seed, episode)) % 2**31)
        r = self.rollout
        low, high = r.control_bounds()
        self.ctrl = self.MPPI(
            self._dynamics, lambda s, u: torch.zeros(s.shape[0], dtype=torch.float64),
            r.nstate, torch.eye(r.nu, dtype=torch.float64) * self.sigma**2,
            num_samples=self.n, horizon=self.family.horizon, device="cpu",
            terminal_state_cost=self._terminal, lambda_=self.lambda_,
            u_min=torch.from_numpy(low), u_max=torch.from_numpy(high),
            noise_mu=torch.zeros(r.nu, dtype=torch.float64))

    def __call__(self, x: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        self.x0, self.params = x, params
        self.ctrl.command(self.torch.from_numpy(x), shift_nominal_trajectory=False)
        z = self.ctrl.U.numpy().reshape(-1).copy()
        self.ctrl.shift_nominal_trajectory()
        low, high = self.rollout.control_bounds()
        return np.clip(z, np.tile(low, self.family.horizon), np.tile(high, self.family.horizon))
