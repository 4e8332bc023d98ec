"""Unicycle model (eq. unicycle_model) and the Lyapunov waypoint controller U(x, w)."""

from __future__ import annotations

import numpy as np
import pytest

from nmpc_gap.arena.unicycle import (
    DT,
    ROBOT_RADIUS,
    U_HIGH,
    U_LOW,
    lyapunov_control,
    lyapunov_rollout,
    pose_step,
    unicycle_step,
    wrap_angle,
    wrap_heading,
)

TWO_PI = 2 * np.pi


def test_constants():
    assert DT == 0.033
    assert ROBOT_RADIUS == 0.055
    np.testing.assert_array_equal(U_LOW, [-0.2, -np.pi])
    np.testing.assert_array_equal(U_HIGH, [0.2, np.pi])
    with pytest.raises(ValueError):
        U_LOW[0] = 0.0  # read-only


def test_wrap_angle_range():
    t = np.array([-1e-20, -np.pi, 0.0, TWO_PI, 3 * TWO_PI + 1.0, -7.0, TWO_PI - 1e-16])
    w = wrap_angle(t)
    assert np.all((w >= 0) & (w < TWO_PI))
    np.testing.assert_allclose(np.cos(w), np.cos(t), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(t), atol=1e-12)


def test_step_matches_equation():
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-1.6, 1.6, 50), rng.uniform(-1.2, 1.2, 50),
                         rng.uniform(0, TWO_PI, 50)])
    u = np.column_stack([rng.uniform(-0.2, 0.2, 50), rng.uniform(-np.pi, np.pi, 50)])
    nxt = unicycle_step(x, u)
    B = np.zeros((50, 3, 2))
    B[:, 0, 0] = np.cos(x[:, 2])
    B[:, 1, 0] = np.sin(x[:, 2])
    B[:, 2, 1] = 1.0
    expected = x + np.einsum("nij,nj->ni", B, u) * 0.033
    np.testing.assert_allclose(nxt[:, :2], expected[:, :2], atol=1e-15)
    np.testing.assert_allclose(nxt[:, 2], np.mod(expected[:, 2], TWO_PI), atol=1e-12)
    assert np.all((nxt[:, 2] >= 0) & (nxt[:, 2] < TWO_PI))


def test_step_broadcasts_and_custom_dt():
    x = np.zeros((4, 1, 3))
    u = np.tile([0.1, 1.0], (7, 1))  # (7, 2)
    out = unicycle_step(x, u, dt=0.5)
    assert out.shape == (4, 7, 3)
    np.testing.assert_allclose(out[0, 0], [0.05, 0.0, 0.5])
    assert unicycle_step([0.0, 0.0, 0.0], [0.2, 0.0]).shape == (3,)


@pytest.mark.parametrize(
    ("states", "controls", "match"),
    [
        (np.zeros((5, 2)), np.zeros((5, 2)), "states"),
        (np.zeros((5, 3)), np.zeros((5, 3)), "controls"),
        (np.zeros((5, 3)), np.zeros((4, 2)), "states and controls"),
        (0.0, np.zeros(2), "states"),
    ],
)
def test_step_bad_shapes(states, controls, match):
    with pytest.raises(ValueError, match=match):
        unicycle_step(states, controls)


def test_step_bad_dt():
    with pytest.raises(ValueError, match="dt"):
        unicycle_step(np.zeros(3), np.zeros(2), dt=0.0)
    with pytest.raises(TypeError, match="dt"):
        unicycle_step(np.zeros(3), np.zeros(2), dt="0.1")


def test_control_formula_unclipped():
    # close waypoints: no saturation, the Robotarium formula exactly
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200),
                         rng.uniform(0, TWO_PI, 200)])
    w = x[:, :2] + rng.uniform(-0.1, 0.1, (200, 2))
    u = lyapunov_control(x, w)
    d = np.linalg.norm(w - x[:, :2], axis=1)
    phi = np.arctan2(w[:, 1] - x[:, 1], w[:, 0] - x[:, 0])
    np.testing.assert_allclose(u[:, 0], 0.8 * d * np.cos(phi - x[:, 2]), atol=1e-15)
    np.testing.assert_allclose(u[:, 1], 3.0 * d * np.sin(phi - x[:, 2]), atol=1e-15)


def test_control_at_waypoint_is_zero_and_gains():
    u = lyapunov_control([0.3, -0.2, 1.0], [0.3, -0.2])
    np.testing.assert_array_equal(u, [0.0, 0.0])
    u = lyapunov_control([0.0, 0.0, 0.0], [0.1, 0.0], linear_gain=1.0, angular_gain=0.0)
    np.testing.assert_allclose(u, [0.1, 0.0])


def test_control_always_in_U():
    rng = np.random.default_rng(2)
    x = np.column_stack([rng.uniform(-3, 3, 5000), rng.uniform(-3, 3, 5000),
                         rng.uniform(-10, 10, 5000)])
    w = rng.uniform(-3, 3, (5000, 2))
    u = lyapunov_control(x, w, linear_gain=5.0, angular_gain=20.0)
    assert np.all((u >= U_LOW) & (u <= U_HIGH))
    assert np.any(u[:, 0] == U_HIGH[0]) and np.any(u[:, 1] == U_LOW[1])  # saturation happens


def test_controller_converges_from_many_headings():
    # 64 start poses around a waypoint, all headings; 2000 closed-loop steps
    n = 64
    rng = np.random.default_rng(3)
    ang = np.linspace(0, TWO_PI, n, endpoint=False)
    radius = rng.uniform(0.05, 1.5, n)
    waypoint = np.array([0.2, -0.1])
    x = np.column_stack([waypoint[0] + radius * np.cos(ang), waypoint[1] + radius * np.sin(ang),
                         rng.uniform(0, TWO_PI, n)])
    x[:8, 2] = np.arctan2(waypoint[1] - x[:8, 1], waypoint[0] - x[:8, 0]) + np.pi  # facing away
    start = np.linalg.norm(x[:, :2] - waypoint, axis=1)
    prev = start
    for _ in range(2000):
        u = lyapunov_control(x, waypoint)
        assert np.all((u >= U_LOW) & (u <= U_HIGH))
        x = unicycle_step(x, u)
        d = np.linalg.norm(x[:, :2] - waypoint, axis=1)
        assert np.all(d <= prev + 1e-12)  # V = d^2 never increases (Euler step, small dt)
        prev = d
    # every start ends within 3 cm (from up to 1.5 m away); most converge to ~1e-12. The rest
    # approach abeam of the waypoint, where v and omega both vanish like d: the controller's
    # known slow (d ~ t**-0.5) sideways approach, not a stall
    assert np.all(prev < 0.03), prev.max()
    assert np.median(prev) < 1e-3


@pytest.mark.parametrize("seed", range(5))
def test_rollout_is_the_model_under_the_controller(seed):
    # eq. (unicycle_model) under U(x, w), step by step, to rounding (the rollout avoids atan2)
    rng = np.random.default_rng(seed)
    x0 = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, TWO_PI)])
    w = x0[:2] + rng.uniform(-0.3, 0.3, (500, 2))
    gains = {"linear_gain": rng.uniform(0.2, 2.0), "angular_gain": rng.uniform(0.5, 5.0)}
    traj = lyapunov_rollout(x0, w, 5, dt=0.05, **gains)
    assert traj.shape == (5, 500, 2)
    x = np.tile(x0, (500, 1))
    for j in range(5):
        x = unicycle_step(x, lyapunov_control(x, w, **gains), dt=0.05)
        np.testing.assert_allclose(traj[j], x[:, :2], rtol=0, atol=1e-12)


def test_rollout_defaults_and_bad_arguments():
    x0, w = np.array([0.1, -0.2, 1.0]), np.array([[0.2, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(lyapunov_rollout(x0, w),
                                  lyapunov_rollout(x0, w, 5, dt=DT, linear_gain=0.8,
                                                   angular_gain=3.0))
    assert lyapunov_rollout(x0, w, 1).shape == (1, 2, 2)
    with pytest.raises(ValueError, match="horizon"):
        lyapunov_rollout(x0, w, 0)
    with pytest.raises(ValueError, match="state"):
        lyapunov_rollout(np.zeros((2, 3)), w)
    with pytest.raises(ValueError, match="waypoints"):
        lyapunov_rollout(x0, np.zeros(2))
    with pytest.raises(ValueError, match="dt"):
        lyapunov_rollout(x0, w, dt=0.0)
    with pytest.raises(ValueError, match="linear_gain"):
        lyapunov_rollout(x0, w, linear_gain=-1.0)


def test_pose_step_is_unicycle_step_on_floats():
    """The environment's scalar step and the vectorised one: the same formula (to rounding:
    math.cos and numpy's SIMD cos may differ in the last bit), headings wrapped alike."""
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200),
                         rng.uniform(0, 2 * np.pi, 200)])
    U = np.column_stack([rng.uniform(-0.2, 0.2, 200), rng.uniform(-np.pi, np.pi, 200)])
    vec = unicycle_step(X, U, 0.033)
    pairs = zip(X.tolist(), U.tolist(), strict=True)
    scalar = np.array([pose_step(*x, *u, 0.033) for x, u in pairs])
    np.testing.assert_allclose(scalar, vec, rtol=0, atol=1e-15)
    assert wrap_heading(-1e-300) == 0.0 and wrap_heading(2 * np.pi) == 0.0


@pytest.mark.parametrize("name", ["linear_gain", "angular_gain"])
def test_bad_gains(name):
    with pytest.raises(ValueError, match=name):
        lyapunov_control(np.zeros(3), np.ones(2), **{name: -1.0})
    with pytest.raises(TypeError, match=name):
        lyapunov_control(np.zeros(3), np.ones(2), **{name: True})


def test_control_bad_shapes():
    with pytest.raises(ValueError, match="waypoints"):
        lyapunov_control(np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="states"):
        lyapunov_control(np.zeros((4, 2)), np.zeros((4, 2)))
