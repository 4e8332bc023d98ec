"""Percentile-sampling waypoint MPC of the paper's robot example (eqs. NMPC-A and NMPC-B).

At state ``x_k`` the controller picks a waypoint ``w`` in the annulus
``0.05 <= ||w - p_k|| <= 0.2`` (intersected with the workspace ``W``). A waypoint is feasible if
the 5-step rollout ``x^j = f(x^{j-1}, U(x^{j-1}, w))`` of the unicycle under the Lyapunov
controller keeps the barrier ``h(x^j) >= 0`` for ``j = 1..5`` (constraints (a)-(d)), with the
other agents held at their current positions (the paper) or predicted at constant velocity.
The augmented cost (NMPC-B) is ``J(w) = S(w)`` if feasible, else 100. ``S`` is a shortest-path
length, defined only in free space, so a waypoint inside a static obstacle also counts as
infeasible (see :meth:`WaypointProblem.feasible` for why this matters in closed loop).

:class:`WaypointProblem` is that problem as a vectorised ``cost`` / ``feasible`` / ``space``
triple; :class:`PercentileMPC` solves it with the generic :func:`nmpc_gap.percentile_minimize`
(the MPC is the optimiser applied to this problem, not a second implementation) and applies
``u = U(x_k, w*)``.

Ties: ``S = 0`` on the whole of a goal cell, so near a goal many sampled waypoints tie at cost 0
and a fresh random choice each step can make the robot chatter at the goal's edge. Exact ties
are resolved by preferring the waypoint nearest to the centre of a goal cell
(:meth:`WaypointProblem.tie_break`), which pulls the robot into the goal.

Fallback: when every sampled waypoint is infeasible the controller returns the safest constant
control (:meth:`WaypointProblem.fallback_control`, :mod:`nmpc_gap.arena.fallback`), flagged
``MPCSolution.fallback = True``: of 26 fixed candidates ``(v, omega)`` held over the horizon, the
one that never enters an obstacle or leaves ``W`` and maximises the smallest barrier value ``h``
against the others' predicted positions; ties go to "stop and turn" (``v = 0``,
``omega = config.fallback_turn_rate``), then to the smaller ``|v|``. So the robot backs away from
an approaching robot instead of waiting for it, and stops and turns when nothing is safer.

State: :meth:`PercentileMPC.act` plans from the environment's exact float64 state
(``info["agent_state"]``, ``info["others_state"]``) when ``info`` has it, else from the float32
observation; rounding a pose to float32 moves it by up to ~1e-7 m, enough for a rollout that
stops on an obstacle's edge to end inside it. Without ``info`` it rebuilds the scene from the
observation's masks; on a vector env's batched observation it returns a batch of controls.

The same problem as a generic :class:`~nmpc_gap.SamplingMPC`: :mod:`.waypoint_sampling`.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.arena.observations import (
    NEEDS,
    batch_inputs,
    observation_batch_size,
    scene_from_observation,
)
from nmpc_gap.arena.scene import Scene, SceneDistribution
from nmpc_gap.arena.shape_scenes import distribution_from_dict
from nmpc_gap.arena.unicycle import U_HIGH, U_LOW
from nmpc_gap.arena.waypoint_batch import BatchStep
from nmpc_gap.arena.waypoint_config import PREDICTIONS, MPCConfig
from nmpc_gap.arena.waypoint_problem import (
    WaypointProblem,
    numba_kernels,
    unicycle_control,
)
from nmpc_gap.arena.waypoint_step import CompiledStep, step_kernel
from nmpc_gap.certify._validation import as_generator, check_costs
from nmpc_gap.certify.percentile import result_at, result_from_costs, select_best
from nmpc_gap.mpc.certificate import (
    ARENA_FAMILY,
    CalibrationCertificate,
    FamilyTerms,
    KeySource,
    register_family_terms,
)
from nmpc_gap.mpc.family import check_attachable
from nmpc_gap.mpc.sampling import SamplingMPC
from nmpc_gap.mpc.solution import MPCSolution
from nmpc_gap.mpc.trust import UntrustedCertificateWarning, check_trust

__all__ = [
    "MPCConfig",
    "WaypointProblem",
    "MPCSolution",
    "PercentileMPC",
    "PREDICTIONS",
    "numba_kernels",
]

ACTION_DTYPE = np.float32
"""dtype of :meth:`PercentileMPC.act`'s controls: ``nmpc_gap/UnicycleGrid-v0``'s action space."""


def _recalibrate_command(data: dict[str, Any]) -> str:
    """The ``nmpc-gap calibrate`` command that remakes an arena certificate."""
    states = " --states closed_loop" if data.get("states") == "closed_loop" else ""
    return (f"nmpc-gap calibrate --environments {data['n_environments'] + data['failures']} "
            f"--samples {data['n_samples']} --epsilon {float(data['epsilon']):g} "
            f"--seed {data['seed']}{states} --out DIR")


register_family_terms(ARENA_FAMILY, FamilyTerms(units="m", recalibrate=_recalibrate_command))
"""The arena's certificates state gaps in metres (path lengths ``S``)."""


@dataclass(init=False)
class PercentileMPC(SamplingMPC):
    """The percentile-sampling waypoint MPC (eqs. NMPC-A/B) with optional run-time certificate.

    A :class:`~nmpc_gap.SamplingMPC` preset: the decision is a waypoint in the annulus around
    the robot, the policy the Lyapunov controller, the cost the shortest-path length ``S``;
    the same problem written with the generic parts is
    :func:`~nmpc_gap.arena.waypoint_sampling.waypoint_sampling_mpc`.

    Parameters
    ----------
    config : MPCConfig, optional
        Controller settings (paper defaults).
    scene_distribution : SceneDistribution, optional
        The environment distribution this controller is deployed on; recorded in the
        configuration a calibration certificate must match.
    rng : int, Generator or None
        Default randomness for :meth:`solve` / :meth:`act`.
    certificate : CalibrationCertificate, optional
        Attached at once (:meth:`attach`).
    backend : {"auto", "numba", "numpy"}
        How a step is computed: ``"numba"`` one fused compiled call (draw, cost, choice,
        control), ``"numpy"`` the vectorised :class:`WaypointProblem`; ``"auto"`` (default)
        numba where it is installed. Not part of the certified configuration: both give the
        same samples, choices and controls (tested). ``kernel`` is its former name.
    batch_parallel : bool
        Spread a batch's robots (:meth:`solve_batch`, ``act`` on a vector env) over numba's
        threads: the same results; faster on idle cores, slower on a loaded machine, where the
        batch waits for its slowest thread (off by default; not part of the configuration).

    Examples
    --------
    >>> from nmpc_gap import PercentileMPC, sample_scene
    >>> scene = sample_scene(0)
    >>> sol = PercentileMPC(rng=0).solve(scene.agent, scene)
    >>> sol.control.shape
    (2,)
    """

    config: MPCConfig
    scene_distribution: SceneDistribution
    rng: Any
    certificate: CalibrationCertificate | None
    backend: str
    batch_parallel: bool

    backends: ClassVar[tuple[str, ...]] = ("numba", "numpy")

    def __init__(
        self,
        config: MPCConfig | None = None,
        scene_distribution: SceneDistribution | None = None,
        rng: Any = None,
        certificate: CalibrationCertificate | None = None,
        backend: str = "auto",
        batch_parallel: bool = False,
        *,
        kernel: str | None = None,
    ) -> None:
        self.config = MPCConfig() if config is None else config
        self.scene_distribution = (SceneDistribution() if scene_distribution is None
                                   else scene_distribution)
        self.rng = rng
        self.certificate = certificate
        self.backend = backend if kernel is None else kernel
        self.batch_parallel = batch_parallel
        if not isinstance(self.config, MPCConfig):
            raise TypeError(f"config must be an MPCConfig, got {type(self.config).__name__}")
        self._rng = as_generator(self.rng)
        self.last_solution: MPCSolution | None = None
        self._steps: tuple[MPCConfig, str, CompiledStep | None, BatchStep] | None = None
        if self.certificate is not None:
            self.attach(self.certificate)

    @property
    def kernel(self) -> str:
        """The former name of :attr:`backend` (``"auto"``, ``"numba"`` or ``"numpy"``)."""
        return self.backend

    @kernel.setter
    def kernel(self, value: str) -> None:
        self.backend = value

    @property
    def n_samples(self) -> int:  # type: ignore[override]
        """``N_p`` (``config.n_samples``)."""
        return self.config.n_samples

    @property
    def horizon(self) -> int:  # type: ignore[override]
        """Rollout steps ``H`` (``config.horizon``)."""
        return self.config.horizon

    @property
    def infeasible_cost(self) -> float:  # type: ignore[override]
        """The cost of an infeasible waypoint (``config.infeasible_cost``)."""
        return self.config.infeasible_cost

    @property
    def backend_in_use(self) -> str:
        """``"numba"`` when the next step runs the compiled step, else ``"numpy"``."""
        return "numba" if self.compiled_steps()[0] is not None else "numpy"

    # ------------------------------------------------------------- certificates
    def certified_settings(self) -> dict[str, Any]:
        """The controller settings and the scene distribution a certificate binds."""
        return {
            "mpc": self.config.to_dict(),
            "scene_distribution": self.scene_distribution.to_dict(),
        }

    def attach(self, certificate: CalibrationCertificate | str | os.PathLike[str], *,
               verify_key: KeySource | None = None, family: Any = None,
               require_signature: bool = False) -> None:
        """Attach a calibration certificate (object or JSON path); refuse a mismatched one.

        A path is loaded with every check of :mod:`nmpc_gap.mpc.certificate` (recomputed
        fields, ``gaps.npz`` beside it, content digest); an object gets the recomputation
        checks. With ``verify_key`` (a key file path, :class:`~nmpc_gap.mpc.signing.SigningKey`
        or HMAC secret bytes) the certificate must carry a signature that verifies. With
        ``family`` (e.g. ``ArenaFamily()``) the certificate must also name that family
        (:func:`nmpc_gap.mpc.family.check_family`); one made for another family is refused.
        A certificate loaded from a file whose signature did not verify under a key warns
        (:class:`~nmpc_gap.mpc.trust.UntrustedCertificateWarning`); ``require_signature=True``
        refuses it instead.
        """
        cert = CalibrationCertificate.for_attach(certificate, verify_key=verify_key,
                                                 require_signature=require_signature)
        check_attachable(cert, family, n_samples=self.config.n_samples,
                         horizon=self.config.horizon, configuration=self.configuration())
        self.certificate = cert

    @classmethod
    def from_certificate(
        cls,
        path: str | os.PathLike[str],
        *,
        scene_distribution: SceneDistribution | None = None,
        rng: Any = None,
        kernel: str = "auto",
        verify_key: KeySource | None = None,
        require_signature: bool = False,
        backend: str | None = None,
    ) -> PercentileMPC:
        """Controller configured as the certificate says (checked as :meth:`attach` does;
        ``verify_key``: the signature must verify). The certificate's ``config`` sets the
        controller, so without a verified signature this warns, and with
        ``require_signature=True`` refuses (:mod:`nmpc_gap.mpc.trust`)."""
        cert = CalibrationCertificate.from_json(path, verify_key=verify_key)
        check_trust(cert, require_signature=require_signature)
        cfg = MPCConfig.from_dict(cert.config["mpc"])
        dist = scene_distribution or distribution_from_dict(cert.config["scene_distribution"])
        mpc = cls(config=cfg, scene_distribution=dist, rng=rng,
                  backend=kernel if backend is None else backend)
        with warnings.catch_warnings():  # warned (once) above
            warnings.simplefilter("ignore", UntrustedCertificateWarning)
            mpc.attach(cert)
        return mpc

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the compiled steps' per-scene caches (rebuilt on first use)."""
        state = self.__dict__.copy()
        state["_steps"] = None
        return state

    # ------------------------------------------------------------------ solving
    def compiled_steps(self) -> tuple[CompiledStep | None, BatchStep]:
        """The backend's steps: the compiled single step (None: the ``"numpy"`` backend, the
        problem object's path) and the batched step of the current ``config`` and
        ``backend`` (rebuilt when either is reassigned)."""
        st = self._steps
        if st is None or st[0] is not self.config or st[1] != self.backend:
            self.check_backend(self.backend)
            compiled = CompiledStep(self.config) if (
                self.backend in ("auto", "numba") and step_kernel() is not None
                and type(self).problem is PercentileMPC.problem) else None
            st = self._steps = (self.config, self.backend, compiled, BatchStep(self.config))
        return st[2], st[3]

    def problem(
        self, state: Any, scene: Scene, others: Any = None, *, others_velocity: Any = None
    ) -> WaypointProblem:
        return WaypointProblem(
            scene, state, others, self.config, others_velocity=others_velocity,
            kernel=self.backend
        )

    def solve(
        self,
        state: Any,
        scene: Scene,
        others: Any = None,
        rng: int | np.random.Generator | None = None,
        *,
        others_velocity: Any = None,
    ) -> MPCSolution:
        """Pick a waypoint by percentile optimisation and return the control to apply.

        The step is :func:`~nmpc_gap.certify.percentile.percentile_minimize` of
        :meth:`WaypointProblem.cost` over its annulus with the goal tie-break, written out:
        with numba the whole step (draw transform, cost, choice, control) is one compiled call
        (:class:`~nmpc_gap.arena.waypoint_step.CompiledStep`, no problem object); otherwise
        :meth:`WaypointProblem.sample_costs`, the core's
        :func:`~nmpc_gap.certify._validation.check_costs` and
        :func:`~nmpc_gap.certify.percentile.result_from_costs`. Either way the same samples
        and answer (tested).
        """
        g = self._rng if rng is None else as_generator(rng)
        compiled = self.compiled_steps()[0]
        step = None if compiled is None else compiled.run(state, scene, others,
                                                          others_velocity, g)
        if step is not None:  # the whole step in one compiled call, no problem object
            pose, W, costs, best, control = step
            res = result_at(W, costs, best)
            prob = None
        else:
            prob = self.problem(state, scene, others, others_velocity=others_velocity)
            pose = prob.state
            n = self.config.n_samples
            W, costs = prob.sample_costs(n, g)
            res = result_from_costs(W, check_costs(costs, n), prob.tie_break)
        feasible = res.cost < self.config.infeasible_cost
        if feasible:
            waypoint = res.x
            if prob is not None:
                control = prob.control(waypoint)
        else:
            if prob is None:
                prob = self.problem(state, scene, others, others_velocity=others_velocity)
            waypoint = pose[:2].copy()
            control = np.clip(prob.fallback_control(), U_LOW, U_HIGH)
        sol = MPCSolution.of_step(waypoint, control, res.cost, feasible, res, self.certificate)
        self.last_solution = sol
        return sol

    @staticmethod
    def planning_state(
        observation: dict[str, Any], info: dict[str, Any] | None = None
    ) -> tuple[Any, Any]:
        """``(agent pose, others' poses)`` to plan from: the environment's exact float64
        ``info["agent_state"]`` / ``info["others_state"]`` where present, else the (float32)
        ``observation["agent"]`` / ``observation["others"]``."""
        info = {} if info is None else info
        try:
            state = info["agent_state"] if "agent_state" in info else observation["agent"]
            others = info["others_state"] if "others_state" in info else observation["others"]
        except (KeyError, TypeError):
            raise ValueError(NEEDS) from None
        return state, others

    def act(self, observation: dict[str, Any], info: dict[str, Any] | None = None) -> np.ndarray:
        """Control for a ``nmpc_gap/UnicycleGrid-v0`` observation, planned from
        :meth:`planning_state` (the exact state in ``info`` when given).

        The scene is ``info["scene"]`` when given, else rebuilt from the observation's
        ``obstacles`` / ``goals`` masks (:func:`~nmpc_gap.arena.observations.
        scene_from_observation`, cached per layout): exact for the paper's grid scenes, while a
        general scene's masks are only a rasterisation (pass ``info``). Without
        ``info["others_velocity"]`` the others are predicted at rest. A vector env's batched
        observation (``agent`` of shape (B, 3)) with its ``info`` gives a (B, 2) batch of
        controls, one robot after the other. The controls have the action space's dtype
        (float32), so ``env.action_space.contains(mpc.act(obs))`` holds.
        """
        size = observation_batch_size(observation)
        if size is None:
            scene, state, others, vel = self._plan_inputs(observation, info)
            control = self.solve(state, scene, others, others_velocity=vel).control
        else:
            scenes, states, others, vels = batch_inputs(observation, info, size)
            control = self._step_batch(states, scenes, others, vels, self._rng)[0]
        return np.asarray(control, dtype=ACTION_DTYPE)

    def _plan_inputs(self, observation: dict[str, Any], info: dict[str, Any] | None
                     ) -> tuple[Scene, Any, Any, Any]:
        """``(scene, state, others, others_velocity)`` of one robot's observation and info."""
        info = {} if info is None else info
        scene = info.get("scene")
        if scene is None:
            scene = scene_from_observation(observation)
        state, others = self.planning_state(observation, info)
        return scene, state, others, info.get("others_velocity")

    def solve_batch(
        self,
        states: Any,
        scenes: Scene | Sequence[Scene],
        others: Sequence[Any] | None = None,
        rng: int | np.random.Generator | None = None,
        *,
        others_velocity: Sequence[Any] | None = None,
    ) -> list[MPCSolution]:
        """One step for ``B`` robots: ``[solve(states[i], scenes[i], others[i], ...)]``.

        The answers are those of ``B`` calls of :meth:`solve` in order with one generator (the
        same draws, tested); with the numba kernel the per-robot set-up is done once for the
        batch. ``scenes`` is one scene for every robot or one per robot; ``others`` /
        ``others_velocity`` one entry per robot (None: the scene's others, at rest).
        ``last_solution`` becomes the last robot's. Like :meth:`solve` (which shares the
        controller's generator), one controller must not be stepped from two threads at once:
        the batch also keeps its stacked arrays on the controller; use one per thread.
        """
        X = np.asarray(states, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"states must be a (B, 3) batch of poses, got shape {X.shape}")
        size = X.shape[0]
        scene_list = [scenes] * size if isinstance(scenes, Scene) else list(scenes)
        lists = {"scenes": scene_list,
                 "others": [None] * size if others is None else list(others),
                 "others_velocity": [None] * size if others_velocity is None
                 else list(others_velocity)}
        for name, value in lists.items():
            if len(value) != size:
                raise ValueError(f"{name} must have one entry per robot ({size}), got "
                                 f"{len(value)}")
        g = self._rng if rng is None else as_generator(rng)
        sols = self._step_batch(X, scene_list, lists["others"], lists["others_velocity"], g,
                                solutions=True)[1]
        if sols:
            self.last_solution = sols[-1]
        return sols

    def _step_batch(self, X: np.ndarray, scenes: list, others: list, vels: list,
                    g: np.random.Generator, *, solutions: bool = False
                    ) -> tuple[np.ndarray, list[MPCSolution]]:
        """Controls ``(B, 2)`` (and, with ``solutions``, the records) of a batch of robots:
        :class:`~nmpc_gap.arena.waypoint_batch.BatchStep` where it applies, else robot by
        robot; either way the answers of single steps in order."""
        size, n, c = X.shape[0], self.config.n_samples, self.config
        compiled, batch = self.compiled_steps()
        layouts = batch.layouts(scenes) if compiled is not None and size else None
        probs: list[WaypointProblem | None] = [None] * size
        if layouts is not None:  # draw, costs, choice and control in one compiled call
            W, costs, best, controls = batch.run(X, scenes, others, vels, g, layouts,
                                                 parallel=self.batch_parallel)
            if best.min() < 0:  # a non-finite cost: refused as the single step refuses it
                check_costs(costs.reshape(-1), size * n)
                raise AssertionError("batch_step_choose refused a batch that check_costs "
                                     "accepts")
            lowest = costs[np.arange(size), best]
        else:
            probs = [self.problem(X[i], scenes[i], others[i], others_velocity=vels[i])
                     for i in range(size)]
            W, costs = np.empty((size, n, 2)), np.empty((size, n))
            for k, pk in enumerate(probs):
                W[k], costs[k] = pk.sample_costs(n, g)
            ties = [pk.tie_break for pk in probs]
            check_costs(costs.reshape(-1), size * n)
            best = costs.argmin(axis=1)  # result_from_costs row by row, ties vectorised
            lowest = costs[np.arange(size), best]
            for k in np.flatnonzero(np.count_nonzero(costs == lowest[:, None], axis=1) > 1):
                best[k] = select_best(costs[k], W[k], ties[k])  # ties: the same lowest
            controls = np.empty((size, 2))
            for k in range(size):
                controls[k] = unicycle_control(c, X[k], W[k, best[k]])
        feasible = lowest < c.infeasible_cost
        for k in np.flatnonzero(~feasible):  # no feasible sample: the fallback control
            pk = probs[k] or self.problem(X[k], scenes[k], others[k], others_velocity=vels[k])
            controls[k] = np.clip(pk.fallback_control(), U_LOW, U_HIGH)
        sols = []
        if solutions:
            for k in range(size):
                res = result_at(W[k], costs[k], best[k])
                ok = bool(feasible[k])
                waypoint = res.x if ok else X[k, :2].copy()
                sols.append(MPCSolution.of_step(waypoint, controls[k].copy(), res.cost, ok, res,
                                                self.certificate))
        return controls, sols
