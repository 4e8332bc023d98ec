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

import functools
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from nmpc_gap._version import __version__
from nmpc_gap.arena.distance_field import DistanceField, distance_field
from nmpc_gap.arena.fallback import fallback_controls, safest_control
from nmpc_gap.arena.grid import EDGE_TOLERANCE, WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.kernel_support import kernel_unsupported
from nmpc_gap.arena.observations import (
    NEEDS,
    observation_batch_size,
    scene_from_observation,
    split_batch,
)
from nmpc_gap.arena.scene import Scene, SceneDistribution, barrier
from nmpc_gap.arena.unicycle import DT, U_HIGH, U_LOW, lyapunov_rollout
from nmpc_gap.certify._validation import (
    as_generator,
    check_nonnegative_float,
    check_positive_float,
    check_positive_int,
)
from nmpc_gap.certify.percentile import percentile_minimize
from nmpc_gap.certify.spaces import Annulus
from nmpc_gap.mpc.certificate import CalibrationCertificate, KeySource, config_hash
from nmpc_gap.mpc.family import check_attachable
from nmpc_gap.mpc.solution import MPCSolution

__all__ = [
    "MPCConfig",
    "WaypointProblem",
    "MPCSolution",
    "PercentileMPC",
    "PREDICTIONS",
    "numba_kernels",
]

PREDICTIONS = ("static", "constant_velocity")
KERNELS = ("auto", "numpy", "numba")


@dataclass(frozen=True, eq=False)
class _Layout:
    """Per-layout data shared by every MPC step in the same obstacles/goals (cached)."""

    field: DistanceField
    goal_centres: np.ndarray
    pad: np.ndarray
    cell: tuple[float, float]
    lattice: np.ndarray
    """``x0, y0, x1, y1, sx, sy`` of ``field``'s lattice, for the numba ``lattice_values``."""


@functools.lru_cache(maxsize=256)
def _layout_cached(obstacles: tuple, goals: tuple, grid_shape: tuple) -> _Layout:
    scene = Scene(
        obstacles=obstacles, goals=goals, agent=(0.0, 0.0, 0.0), others=(), grid_shape=grid_shape
    )
    centres = np.array([scene.cell_center(r, c) for r, c in goals]).reshape(-1, 2)
    f = distance_field(scene)
    lattice = np.array([f.xs[0], f.ys[0], f.xs[-1], f.ys[-1],
                        (f.xs.size - 1) / (f.xs[-1] - f.xs[0]),
                        (f.ys.size - 1) / (f.ys[-1] - f.ys[0])])  # fmt: skip
    return _Layout(f, centres, scene.padded_masks[0], scene.cell_size, lattice)


def _layout(scene: Scene) -> _Layout:
    if not scene.is_grid:  # general geometry: S from the general lattice, goal-region centres
        f = distance_field(scene)
        centres = np.array([g.centre for g in scene.goal_regions], dtype=float).reshape(-1, 2)
        lattice = np.array([f.xs[0], f.ys[0], f.xs[-1], f.ys[-1],
                            (f.xs.size - 1) / (f.xs[-1] - f.xs[0]),
                            (f.ys.size - 1) / (f.ys[-1] - f.ys[0])])  # fmt: skip
        return _Layout(f, centres, scene.padded_masks[0], scene.cell_size, lattice)
    return _layout_cached(scene.obstacles, scene.goals, scene.grid_shape)


@functools.cache
def numba_kernels() -> tuple[Callable[..., None], Callable[..., None]] | None:
    """``(feasible_kernel, lattice_values)`` of :mod:`nmpc_gap.arena.numba_kernels`, or None
    when numba is not installed (compiled on first call, cached on disk by numba)."""
    try:
        from nmpc_gap.arena.numba_kernels import feasible_kernel, lattice_values
    except ImportError:
        return None
    return feasible_kernel, lattice_values


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the percentile waypoint MPC; defaults are the paper's values."""

    n_samples: int = 300
    """N_p: waypoints sampled per control step (Theorem 1)."""

    horizon: int = 5
    """Rollout length in steps for constraints (a)-(d)."""

    dt: float = DT
    """Model time step, seconds (eq. unicycle_model)."""

    r_min: float = 0.05
    """Inner radius of the waypoint annulus, metres."""

    r_max: float = 0.2
    """Outer radius of the waypoint annulus, metres."""

    infeasible_cost: float = 100.0
    """Cost of a waypoint whose rollout violates h >= 0 (eq. NMPC-B)."""

    barrier_margin: float = 0.18
    """Agent separation margin in the barrier h, metres (eq. robotarium_barrier)."""

    linear_gain: float = 0.8
    """Gain of the Lyapunov controller's linear velocity."""

    angular_gain: float = 3.0
    """Gain of the Lyapunov controller's angular velocity."""

    others_prediction: str = "static"
    """How other agents move during the rollout: "static" (the paper) or "constant_velocity"."""

    fallback_turn_rate: float = 1.0
    """Angular velocity (rad/s) of the "stop and turn" fallback candidate, the one preferred on
    ties when no waypoint is feasible (see :mod:`nmpc_gap.arena.fallback`)."""

    def __post_init__(self) -> None:
        check_positive_int("n_samples", self.n_samples)
        check_positive_int("horizon", self.horizon)
        for name in ("dt", "r_max", "infeasible_cost"):
            check_positive_float(name, getattr(self, name))
        for name in ("r_min", "barrier_margin", "linear_gain", "angular_gain"):
            check_nonnegative_float(name, getattr(self, name))
        if self.r_min > self.r_max:
            raise ValueError(f"r_min must be <= r_max, got r_min={self.r_min}, r_max={self.r_max}")
        if self.others_prediction not in PREDICTIONS:
            raise ValueError(
                f"others_prediction must be one of {PREDICTIONS}, got {self.others_prediction!r}"
            )
        if not (
            math.isfinite(self.fallback_turn_rate)
            and abs(self.fallback_turn_rate) <= float(U_HIGH[1])
        ):
            raise ValueError(
                f"fallback_turn_rate must be in [-pi, pi], got {self.fallback_turn_rate!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _pose(name: str, value: Any) -> np.ndarray:
    x = np.asarray(value, dtype=float).reshape(-1)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be a finite pose (x, y, heading), got {value!r}")
    return x


def check_positions(name: str, value: Any) -> np.ndarray:
    """Uncontrolled agents' ``(m, 2)`` positions (C-contiguous) from positions or ``(m, 3)``
    poses; a ``ValueError`` naming ``name`` unless finite and of one of those shapes."""
    o = np.asarray(value, dtype=float)
    if o.ndim == 1 and o.size == 0:
        o = o.reshape(0, 2)
    if o.ndim != 2 or o.shape[1] not in (2, 3) or not np.all(np.isfinite(o)):
        raise ValueError(
            f"{name} must be finite (m, 2) positions or (m, 3) poses, got shape {o.shape}"
        )
    return np.ascontiguousarray(o[:, :2])


class WaypointProblem:
    """One MPC step as a vectorised optimisation problem (eq. NMPC-B).

    Parameters
    ----------
    scene : Scene
        Obstacles and goals (agents' poses in it are ignored; pass the current ones).
    state : array_like (3,)
        Current pose ``x_k`` of the controlled robot.
    others : array_like (m, 2) or (m, 3), optional
        Current positions (or poses) of the uncontrolled agents; default: the scene's.
    config : MPCConfig, optional
    others_velocity : array_like (m, 2), optional
        Planar velocities for ``others_prediction="constant_velocity"`` (zero if omitted).
    kernel : {"auto", "numpy", "numba"}
        Implementation of :meth:`feasible`: the numpy reference, or the optional compiled kernel
        (same results, ~10x faster); "auto" uses numba when it is installed. The kernel is the
        built-in model only: a subclass overriding :meth:`rollout`, :meth:`feasible` or
        :meth:`cost` (or a scene it cannot represent,
        :func:`~nmpc_gap.arena.kernel_support.kernel_unsupported`) runs numpy under "auto" and
        is refused under "numba".

    Attributes
    ----------
    space : Annulus
        ``{w : r_min <= ||w - p_k|| <= r_max} ∩ W``, sampled uniformly in area.
    """

    def __init__(
        self,
        scene: Scene,
        state: Any,
        others: Any = None,
        config: MPCConfig | None = None,
        *,
        others_velocity: Any = None,
        kernel: str = "auto",
    ) -> None:
        if kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
        self._kernels = None if kernel == "numpy" else numba_kernels()
        if kernel == "numba" and self._kernels is None:
            raise ImportError("kernel='numba' needs numba: pip install 'nmpc-gap[fast]'")
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
        custom = () if self._kernels is None else kernel_unsupported(
            type(self), WaypointProblem, scene)
        if custom:
            if kernel == "numba":
                raise ValueError(f"kernel='numba' is the compiled form of the built-in waypoint "
                                 f"problem only, and this one has {', '.join(custom)}: use "
                                 "kernel='numpy' (or 'auto', which then runs numpy)")
            self._kernels = None  # never the built-in model in place of the user's parts
        self.scene = scene
        self.config = config if config is not None else MPCConfig()
        self.state = _pose("state", state)
        self.others = check_positions("others", scene.other_positions if others is None else others)
        c = self.config
        m = self.others.shape[0]
        vel = np.zeros((m, 2))
        if c.others_prediction == "constant_velocity" and others_velocity is not None:
            vel = check_positions("others_velocity", others_velocity)
            if vel.shape != (m, 2):
                raise ValueError(f"others_velocity must have shape ({m}, 2), got {vel.shape}")
        steps = c.dt * np.arange(1, c.horizon + 1)
        self.others_trajectory = self.others + steps[:, None, None] * vel
        """Predicted other-agent positions at rollout steps 1..H, ``(H, m, 2)``."""
        # static others need no per-step copy: (m, 2) broadcasts against every rollout step
        self._others_at = self.others if not vel.any() else self.others_trajectory[:, None]
        if not scene.in_workspace(self.state[:2]):
            raise ValueError(f"state must lie in the workspace W, got {self.state.tolist()}")
        # the pose is in W and the radii are checked by MPCConfig: no re-validation needed
        self.space = Annulus.unchecked(self.state, c.r_min, c.r_max, scene.workspace_low,
                                       scene.workspace_high)
        lay = _layout(scene)
        self.field = lay.field
        self._layout = lay

    # ------------------------------------------------------------------ model
    def rollout(self, waypoints: np.ndarray) -> np.ndarray:
        """Positions ``p^1..p^H`` of the closed-loop rollout for each waypoint, ``(H, n, 2)``.

        Constraints (a), (b), (d): :func:`~nmpc_gap.arena.unicycle.lyapunov_rollout` from
        ``x^0 = x_k`` with this configuration's horizon, time step and gains.
        """
        c = self.config
        return lyapunov_rollout(self.state, waypoints, c.horizon, dt=c.dt,
                                linear_gain=c.linear_gain, angular_gain=c.angular_gain)

    def feasible(self, waypoints: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: ``w`` is in free space and ``h(x^j) >= 0`` for ``j = 1..H``.

        Constraint (c) along the rollout, plus ``w`` itself outside the static obstacles: ``S``
        is a shortest-path length and no path starts inside an obstacle, so ``S(w)`` is
        undefined there and such a waypoint is scored as infeasible. (Scored with the lattice's
        fill value instead, a robot pressed against a wall chases waypoints inside it and
        stalls: 80.5 % goal rate over 200 episodes against 98.5 % with this rule.)
        """
        W = np.asarray(waypoints, dtype=float)
        if self._kernels is not None:
            return self._feasible_compiled(W)
        P = self.rollout(W)
        h = barrier(P, self.scene, self._others_at, self.config.barrier_margin)
        return np.all(h >= 0.0, axis=0) & ~self.scene.in_obstacle(W)

    def _feasible_compiled(self, W: np.ndarray) -> np.ndarray:
        assert self._kernels is not None
        c = self.config
        w, h = self._layout.cell
        params = np.array([
            *self.state, c.horizon, c.dt, c.linear_gain, c.angular_gain,
            float(U_HIGH[0]) * c.dt, float(U_HIGH[1]) * c.dt, c.barrier_margin,
            *WORKSPACE_LOW, *WORKSPACE_HIGH, w, h, EDGE_TOLERANCE / w, EDGE_TOLERANCE / h,
        ])  # fmt: skip
        out = np.empty(W.shape[0], dtype=bool)
        feasible_kernel, _ = self._kernels
        feasible_kernel(np.ascontiguousarray(W), params, self.others_trajectory,
                        self._layout.pad, out)  # fmt: skip
        return out

    def cost(self, waypoints: np.ndarray) -> np.ndarray:
        """Augmented cost (eq. NMPC-B): ``S(w)`` if :meth:`feasible`, else ``infeasible_cost``."""
        W = np.asarray(waypoints, dtype=float)
        ok = self.feasible(W)
        if self._kernels is None:
            return np.where(ok, self.field(W), self.config.infeasible_cost)
        out = np.empty(W.shape[0])
        _, lattice_values = self._kernels
        lattice_values(np.ascontiguousarray(W), ok, self._layout.lattice, self.field.values,
                       self.config.infeasible_cost, out)  # fmt: skip
        return out

    def fallback_control(self) -> np.ndarray:
        """The safest constant control ``(v, omega)`` for when no waypoint is feasible.

        :func:`~nmpc_gap.arena.fallback.safest_control` over
        :func:`~nmpc_gap.arena.fallback.fallback_controls` with this problem's horizon, time
        step, barrier margin and predicted other-agent positions :attr:`others_trajectory`.
        """
        c = self.config
        controls = fallback_controls(c.fallback_turn_rate)
        best, _ = safest_control(self.scene, self.state, self.others_trajectory, controls,
                                 dt=c.dt, margin=c.barrier_margin)
        return controls[best].copy()

    def tie_break(self, waypoints: np.ndarray) -> np.ndarray:
        """Score among exactly tied costs: distance to the nearest goal-cell centre."""
        d = waypoints[:, None, :] - self._layout.goal_centres[None, :, :]
        return np.min(np.einsum("nkj,nkj->nk", d, d), axis=1)

    def control(self, waypoint: Any) -> np.ndarray:
        """``u = U(x_k, w)`` for waypoint ``w``: the rollout's first step (equal to
        :func:`lyapunov_control` to rounding, tested)."""
        c = self.config
        dx = float(waypoint[0]) - self.state[0]
        dy = float(waypoint[1]) - self.state[1]
        cos_t, sin_t = math.cos(self.state[2]), math.sin(self.state[2])
        u = np.array(
            [(dx * cos_t + dy * sin_t) * c.linear_gain, (dy * cos_t - dx * sin_t) * c.angular_gain]
        )
        return np.clip(u, U_LOW, U_HIGH, out=u)


@dataclass
class PercentileMPC:
    """The percentile-sampling waypoint MPC (eqs. NMPC-A/B) with optional run-time certificate.

    Parameters
    ----------
    config : MPCConfig, optional
        Controller settings (paper defaults).
    scene_distribution : SceneDistribution, optional
        The environment distribution this controller is deployed on; recorded in the
        configuration a calibration certificate must match.
    rng : int, Generator or None
        Default randomness for :meth:`solve` / :meth:`act`.

    Examples
    --------
    >>> from nmpc_gap import PercentileMPC, sample_scene
    >>> scene = sample_scene(0)
    >>> sol = PercentileMPC(rng=0).solve(scene.agent, scene)
    >>> sol.control.shape
    (2,)
    """

    config: MPCConfig = field(default_factory=MPCConfig)
    scene_distribution: SceneDistribution = field(default_factory=SceneDistribution)
    rng: Any = None
    certificate: CalibrationCertificate | None = None
    kernel: str = "auto"
    """Feasibility implementation, see :class:`WaypointProblem` (not part of the certified
    configuration: both kernels give the same results)."""

    def __post_init__(self) -> None:
        if not isinstance(self.config, MPCConfig):
            raise TypeError(f"config must be an MPCConfig, got {type(self.config).__name__}")
        self._rng = as_generator(self.rng)
        self.last_solution: MPCSolution | None = None
        if self.certificate is not None:
            self.attach(self.certificate)

    # ------------------------------------------------------------- certificates
    def configuration(self) -> dict[str, Any]:
        """What a calibration certificate for this controller must have been made for."""
        return {
            "mpc": self.config.to_dict(),
            "scene_distribution": self.scene_distribution.to_dict(),
            "package_version": __version__,
        }

    def config_hash(self) -> str:
        return config_hash(self.configuration())

    def attach(self, certificate: CalibrationCertificate | str | os.PathLike[str], *,
               verify_key: KeySource | None = None, family: Any = None) -> None:
        """Attach a calibration certificate (object or JSON path); refuse a mismatched one.

        A path is loaded with every check of :mod:`nmpc_gap.mpc.certificate` (recomputed
        fields, ``gaps.npz`` beside it, content digest); an object gets the recomputation
        checks. With ``verify_key`` (a key file path, :class:`~nmpc_gap.mpc.signing.SigningKey`
        or HMAC secret bytes) the certificate must carry a signature that verifies. With
        ``family`` (e.g. ``ArenaFamily()``) the certificate must also name that family
        (:func:`nmpc_gap.mpc.family.check_family`); one made for another family is refused.
        """
        cert = CalibrationCertificate.for_attach(certificate, verify_key=verify_key)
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
    ) -> PercentileMPC:
        """Controller configured as the certificate says (checked as :meth:`attach` does;
        ``verify_key``: the signature must verify)."""
        cert = CalibrationCertificate.from_json(path, verify_key=verify_key)
        cfg = MPCConfig(**cert.config["mpc"])
        params = {k: v for k, v in cert.config["scene_distribution"].items() if k != "kind"}
        dist = scene_distribution or SceneDistribution(**params)
        mpc = cls(config=cfg, scene_distribution=dist, rng=rng, kernel=kernel)
        mpc.attach(cert)
        return mpc

    # ------------------------------------------------------------------ solving
    def problem(
        self, state: Any, scene: Scene, others: Any = None, *, others_velocity: Any = None
    ) -> WaypointProblem:
        return WaypointProblem(
            scene, state, others, self.config, others_velocity=others_velocity, kernel=self.kernel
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
        """Pick a waypoint by percentile optimisation and return the control to apply."""
        prob = self.problem(state, scene, others, others_velocity=others_velocity)
        g = self._rng if rng is None else as_generator(rng)
        res = percentile_minimize(
            prob.cost, prob.space, self.config.n_samples, rng=g, tie_break=prob.tie_break
        )
        feasible = res.cost < self.config.infeasible_cost
        if feasible:
            waypoint = res.x
            control = prob.control(waypoint)
        else:
            waypoint = prob.state[:2].copy()
            control = prob.fallback_control()
        sol = MPCSolution.of_step(waypoint, np.clip(control, U_LOW, U_HIGH), float(res.cost),
                                  bool(feasible), res, self.certificate)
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
        controls, one robot after the other.
        """
        size = observation_batch_size(observation)
        if size is not None:
            out = np.empty((size, 2))
            for i, (obs_i, info_i) in enumerate(split_batch(observation, info, size)):
                out[i] = self.act(obs_i, info_i)
            return out
        info = {} if info is None else info
        scene = info.get("scene")
        if scene is None:
            scene = scene_from_observation(observation)
        state, others = self.planning_state(observation, info)
        vel = info.get("others_velocity")
        return self.solve(state, scene, others, others_velocity=vel).control
