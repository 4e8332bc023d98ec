"""The generic sampling MPC: your dynamics, cost, constraints and decision space (eq. NMPC-B).

At state ``x`` the controller samples ``n_samples`` decisions ``Z`` uniformly from the space,
rolls each out with ``dynamics`` under ``policy`` for ``horizon`` steps, scores them with the
augmented cost (the cost where every constraint is >= 0, else ``infeasible_cost``) and keeps
the best by the core's :func:`~nmpc_gap.percentile_minimize`, the optimiser used for Rastrigin
or TSP. So the solution is in the ``100(1 - epsilon)`` %-ile of the step's problem with
confidence ``1 - (1 - epsilon)^N_p`` (Theorem 1), and a calibration certificate made for this
controller's :meth:`~SamplingMPC.configuration` bounds its optimality gap (Theorem 3).

Per-step data (other agents, a moving goal, obstacles) goes in ``params``: ``solve(x,
params={...})``. It reaches every callable whose signature has a ``params`` parameter (or
``**kwargs``), decided once when the controller is built; the constructor's ``params`` is the
default, and two dicts are merged (the step's keys win).

Fallback, when no sampled decision is feasible (``sol.fallback = True``): by default the first
control of the *safest* sample, the one whose smallest constraint value is largest. Among the
plans the sampler saw it is the least violating, and it is a control of the model's own input
set; zero control is no safe default in general (a double integrator keeps its velocity, a
robot on a slope rolls). ``fallback=`` sets a control array (nu,) or a callable
``fallback(x)`` / ``fallback(x, params=...)`` instead; ``sol.decision`` is the safest sample in
every case.
"""

from __future__ import annotations

import json
import os
import warnings
from typing import Any, ClassVar

import numpy as np

from nmpc_gap._version import __version__
from nmpc_gap.certify._validation import as_generator, check_positive_float, check_positive_int
from nmpc_gap.certify.percentile import PercentileResult, percentile_minimize
from nmpc_gap.mpc.callables import UserFunction, check_output
from nmpc_gap.mpc.certificate import CalibrationCertificate, KeySource, config_hash
from nmpc_gap.mpc.control_sequence import control_sequence_space
from nmpc_gap.mpc.family import check_attachable
from nmpc_gap.mpc.problem import StepModel, StepProblem
from nmpc_gap.mpc.solution import MPCSolution

__all__ = ["SamplingMPC"]

NO_PARAMS = ("params were given but no callable takes them: give dynamics, cost, constraints, "
             "policy, space, tie_break or fallback a `params` keyword parameter")


class SamplingMPC:
    """Sampling ("percentile") MPC of any vectorised model, with an optional certificate.

    Parameters
    ----------
    dynamics : callable or None
        ``dynamics(X, U) -> X_next``: ``X`` (n, nx), ``U`` (n, nu); one model step. None when
        ``rollout`` is given.
    cost : callable
        ``cost(traj, Z) -> (n,)``: ``traj`` (n, horizon + 1, nx) is ``x_0 .. x_H``, ``Z`` (n, dz).
        Must be finite for every sample (infeasible ones too) and below ``infeasible_cost``.
    space : Space or callable
        The decision space of ``Z`` (e.g. :func:`control_sequence_space`), or ``space(x)``
        returning it for state ``x`` (e.g. a box around the robot). With a ``rollout`` that
        has ``control_bounds()`` (a :class:`~nmpc_gap.mujoco.MujocoRollout`: the model's
        ``actuator_ctrlrange``) it defaults to ``control_sequence_space(low, high, horizon)``.
    horizon : int
        ``H``, model steps per rollout.
    constraints : sequence of callables
        ``h(traj, Z) -> (n,)`` or ``(n, horizon)``; a decision is feasible iff every value of
        every constraint is ``>= 0``.
    policy : callable or None
        ``policy(X, Z, j) -> U`` (n, nu) at step ``j``; None: ``Z`` is the control sequence
        (``dz = horizon * nu``, ``U_j = Z[:, j*nu:(j+1)*nu]``).
    n_samples : int
        ``N_p``, decisions sampled per step (see :func:`nmpc_gap.samples_needed`).
    infeasible_cost : float
        Cost of an infeasible decision (eq. NMPC-B); above every feasible cost.
    rng : int, Generator or None
        Default randomness of :meth:`solve`.
    nx, nu : int, optional
        State and control sizes, checked when given (else ``nx = len(x)``, ``nu`` from the space
        or the policy's output).
    params : any, optional
        Default per-step data (see the module docstring).
    fallback : None, array_like (nu,) or callable
        The control when no sample is feasible; None: the safest sample's first control.
    rollout : callable, optional
        ``rollout(x0, Z) -> traj`` (n, horizon + 1, nx), the whole horizon in one call (e.g.
        :class:`~nmpc_gap.mujoco.MujocoRollout`), instead of ``dynamics``; ``Z`` is the control
        sequence (no ``policy``).
    tie_break : callable, optional
        ``tie_break(Z) -> (n,)``, the lowest wins among exactly tied costs.
    nan_policy : {"raise", "worst"}
        For non-finite costs, as in :func:`nmpc_gap.percentile_minimize`.
    identity : JSON-able, optional
        What the problem is (a name, its settings); part of :meth:`configuration`, so a
        certificate made for another problem is refused.
    certificate : CalibrationCertificate or path, optional
        Attached at once (:meth:`attach`).
    backend : str
        How a step is computed, one of :attr:`backends` (here ``"numpy"``: vectorised numpy
        rollouts; a preset such as :class:`~nmpc_gap.PercentileMPC` adds ``"numba"``, a fused
        compiled step). Not part of the certified configuration: every backend gives the same
        samples and answer.

    Examples
    --------
    >>> import numpy as np
    >>> from nmpc_gap import SamplingMPC, control_sequence_space
    >>> mpc = SamplingMPC(lambda X, U: X + 0.1 * U,                  # 1-D integrator
    ...                   lambda traj, Z: np.abs(traj[:, -1, 0] - 1.0),
    ...                   control_sequence_space([-1.0], [1.0], horizon=5), horizon=5, rng=0)
    >>> sol = mpc.solve([0.0])
    >>> sol.control.shape, bool(sol.feasible)
    ((1,), True)

    Per-step data, here a moving goal, without rebuilding the controller:

    >>> def to_goal(traj, Z, params):
    ...     return ((traj[:, 1:, 0] - params["goal"]) ** 2).mean(axis=1)
    >>> mpc = SamplingMPC(lambda X, U: X + 0.1 * U, to_goal,
    ...                   control_sequence_space([-1.0], [1.0], horizon=5), horizon=5, rng=0)
    >>> x = np.zeros(1)
    >>> for k in range(20):
    ...     sol = mpc.solve(x, params={"goal": 0.02 * k})
    ...     x = x + 0.1 * sol.control
    >>> bool(abs(x[0] - 0.02 * 19) < 0.1)
    True
    """

    def __init__(
        self,
        dynamics: Any = None,
        cost: Any = None,
        space: Any = None,
        *,
        horizon: int = 5,
        constraints: Any = (),
        policy: Any = None,
        n_samples: int = 300,
        infeasible_cost: float = 100.0,
        rng: Any = None,
        nx: int | None = None,
        nu: int | None = None,
        params: Any = None,
        fallback: Any = None,
        tie_break: Any = None,
        nan_policy: str = "raise",
        identity: Any = None,
        certificate: Any = None,
        backend: str = "numpy",
        rollout: Any = None,
    ) -> None:
        self.backend = self.check_backend(backend)
        self.horizon = check_positive_int("horizon", horizon)
        if space is None:
            space = self._default_space(rollout)
        self.n_samples = check_positive_int("n_samples", n_samples)
        self.infeasible_cost = check_positive_float("infeasible_cost", infeasible_cost)
        if nan_policy not in ("raise", "worst"):
            raise ValueError(f"nan_policy must be 'raise' or 'worst', got {nan_policy!r}")
        sizes = {k: None if v is None else check_positive_int(k, v)
                 for k, v in (("nx", nx), ("nu", nu))}
        self.model = StepModel(
            dynamics, cost, space, horizon=self.horizon, constraints=constraints, policy=policy,
            tie_break=tie_break, infeasible_cost=self.infeasible_cost, nan_policy=nan_policy,
            rollout=rollout, **sizes,
        )
        self.params = params
        self.fallback = self._check_fallback(fallback)
        self._takes_params = self.model.takes_params or (
            isinstance(self.fallback, UserFunction) and self.fallback.takes_params)
        if params is not None and not self._takes_params:
            raise ValueError(NO_PARAMS)
        try:
            json.dumps(identity)
        except (TypeError, ValueError) as err:
            raise TypeError(
                f"identity must be JSON-serialisable, got {identity!r} ({err})") from None
        self.identity = identity
        self.rng = rng
        self._rng = as_generator(rng)
        self.certificate: CalibrationCertificate | None = None
        self.last_solution: MPCSolution | None = None
        if certificate is not None:
            self.attach(certificate)

    backends: ClassVar[tuple[str, ...]] = ("numpy",)
    """The backends this controller can step with (the first listed is the default)."""

    @classmethod
    def check_backend(cls, backend: str) -> str:
        """``backend`` if this controller class can step with it, else a ValueError naming it."""
        if backend not in (*cls.backends, "auto"):
            raise ValueError(f"backend must be one of {', '.join(map(repr, cls.backends))} (or "
                             f"'auto'), got {backend!r}")
        return cls.backends[0] if backend == "auto" else backend

    @property
    def backend_in_use(self) -> str:
        """The backend the next step runs on."""
        return self.backend

    def _default_space(self, rollout: Any) -> Any:
        """``control_sequence_space`` of ``rollout.control_bounds()``; else an error."""
        bounds = getattr(rollout, "control_bounds", None)
        if not callable(bounds):
            raise TypeError("space is required (e.g. control_sequence_space(low, high, horizon))"
                            " unless rollout has control_bounds() (e.g. MujocoRollout)")
        low, high = bounds()
        return control_sequence_space(low, high, self.horizon)

    def _check_fallback(self, fallback: Any) -> Any:
        if fallback is None or callable(fallback):
            return None if fallback is None else UserFunction("fallback", fallback)
        u = np.asarray(fallback, dtype=float)
        nu = self.model.nu
        if u.ndim != 1 or (nu is not None and u.shape != (nu,)) or not np.all(np.isfinite(u)):
            want = "(nu,)" if nu is None else f"({nu},)"
            raise ValueError(f"fallback must be a finite control of shape {want} or a callable "
                             f"fallback(x), got {fallback!r}")
        u.setflags(write=False)
        return u

    # ------------------------------------------------------------- certificates
    def configuration(self) -> dict[str, Any]:
        """What a calibration certificate for this controller must have been made for: the
        plain JSON dict of :meth:`certified_settings` and the package version."""
        return {**self.certified_settings(), "package_version": __version__}

    def certified_settings(self) -> dict[str, Any]:
        """The settings a certificate binds (here the sampling settings under ``"mpc"`` and the
        user's ``identity`` of the problem; a preset states its own)."""
        return {
            "controller": "SamplingMPC",
            "mpc": {"n_samples": self.n_samples, "horizon": self.horizon,
                    "infeasible_cost": self.infeasible_cost},
            "identity": self.identity,
        }

    def config_hash(self) -> str:
        return config_hash(self.configuration())

    def attach(self, certificate: CalibrationCertificate | str | os.PathLike[str], *,
               verify_key: KeySource | None = None, family: Any = None,
               require_signature: bool = False) -> None:
        """Attach a calibration certificate (object or JSON path); refuse a mismatched one.

        Checked as :meth:`nmpc_gap.PercentileMPC.attach` checks it (recomputed fields, digest,
        ``gaps.npz`` beside a file, the signature with ``verify_key``), then its ``config``
        against :meth:`configuration`: a certificate for another ``n_samples``, ``horizon``,
        ``infeasible_cost``, ``identity`` or package version is refused, naming the fields.
        A certificate calibrated for a problem family (``calibrate(..., family=...)``, see
        :mod:`nmpc_gap.mpc.family`) needs ``family``: one made for another family name,
        identity, ``n_samples``, ``horizon`` or ``infeasible_cost`` is refused, naming it.
        A loaded certificate without a verified signature warns; ``require_signature=True``
        refuses it (:mod:`nmpc_gap.mpc.trust`).
        """
        cert = CalibrationCertificate.for_attach(certificate, verify_key=verify_key,
                                                 require_signature=require_signature)
        check_attachable(cert, family, n_samples=self.n_samples, horizon=self.horizon,
                         infeasible_cost=self.infeasible_cost,
                         configuration=None if cert.records_family else self.configuration(),
                         model=self.model)
        self.certificate = cert

    # ------------------------------------------------------------------ solving
    def _params(self, params: Any) -> Any:
        base = self.params
        if params is None:
            return base
        if not self._takes_params:
            raise ValueError(NO_PARAMS)
        if isinstance(base, dict) and isinstance(params, dict):
            return {**base, **params}
        return params

    def problem(self, x: Any, *, params: Any = None) -> StepProblem:
        """The step's problem at state ``x``: ``problem.cost(Z)`` (augmented) and
        ``problem.space``, for ``percentile_minimize(problem.cost, problem.space, N)``."""
        return StepProblem(self.model, self.model.state(x), self._params(params))

    def solve(
        self, x: Any, rng: int | np.random.Generator | None = None, *, params: Any = None
    ) -> MPCSolution:
        """Sample, roll out and score ``n_samples`` decisions at state ``x``; the best one's
        first control (or the fallback when none is feasible)."""
        prob = self.problem(x, params=params)
        g = self._rng if rng is None else as_generator(rng)
        res = percentile_minimize(prob.cost, prob.space, self.n_samples, rng=g,
                                  tie_break=prob.tie_break)
        margin = prob.margin(res.samples)
        feasible = bool(margin[res.index] >= 0.0)
        if feasible:
            decision, control = res.x, prob.control(res.x)
        else:
            decision, control = self._fallback(prob, res, margin)
        sol = MPCSolution.of_step(decision, control, res.cost, feasible, res, self.certificate)
        self.last_solution = sol
        return sol

    def _fallback(
        self, prob: StepProblem, res: PercentileResult, margin: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        if np.any(margin >= 0.0):
            warnings.warn(
                f"a feasible sample cost at least infeasible_cost={self.infeasible_cost}, so an "
                "infeasible one was chosen; raise infeasible_cost above every feasible cost",
                RuntimeWarning, stacklevel=3,
            )
        decision = res.samples[int(np.argmax(margin))]
        fb = self.fallback
        if fb is None:
            return decision, prob.control(decision)
        nu = prob.control(decision).shape[0] if self.model.nu is None else self.model.nu
        if isinstance(fb, np.ndarray):
            if fb.shape != (nu,):
                raise ValueError(f"fallback must be a control of shape ({nu},), got shape "
                                 f"{fb.shape}")
            return decision, fb.copy()
        u = check_output(fb(prob.params, prob.x), (nu,), fb.name, f" for x of shape {prob.x.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"{fb.name} returned a non-finite control {u.tolist()}")
        return decision, np.array(u, dtype=float)

    def __repr__(self) -> str:
        m = self.model
        model = m.dynamics if m.dynamics is not None else m.whole
        return (f"SamplingMPC({model.name}, {m.cost.name}, horizon={self.horizon}, "
                f"n_samples={self.n_samples}, constraints={len(m.constraints)})")
