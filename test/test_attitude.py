"""Attitude integration: analytic rotations, a per-sample loop, scipy, streaming."""
import itertools

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from rollover_kinematics.core import attitude
from rollover_kinematics.errors import RolloverError
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.reference import rk4_loop

RATE = 10_000
T = np.arange(30_001) / RATE


def wobbling_rates(t):
    return np.stack([7 * np.sin(3 * t) + 1, 2 * np.cos(5 * t), 0.5 * np.sin(11 * t)], axis=1)


@pytest.mark.parametrize('integrator', attitude.INTEGRATORS)
def test_constant_rate_about_a_fixed_axis_is_exact(integrator):
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    rate = np.radians(400.0)
    omega = np.tile(rate * axis, (T.size, 1))
    q0 = quat.from_rpy(np.radians(23.0), 0.0, 0.0)
    q = attitude.integrate_orientation(q0, T, omega, integrator)
    expected = quat.multiply(q0, np.concatenate(
        [np.cos(rate * T / 2)[:, None], np.sin(rate * T / 2)[:, None] * axis], axis=1))
    assert np.degrees(quat.angle_between(q, expected)).max() < 1e-9


def test_rk4_equals_the_per_sample_loop():
    omega = wobbling_rates(T[:4001])
    q0 = quat.normalize(np.array([0.9, 0.1, -0.2, 0.3]))
    np.testing.assert_allclose(attitude.integrate_orientation(q0, T[:4001], omega, 'rk4'),
                               rk4_loop(q0, T[:4001], omega), atol=1e-13)


@pytest.mark.parametrize('integrator', attitude.INTEGRATORS)
def test_varying_rate_matches_an_accurate_ode_solution(integrator):
    omega = wobbling_rates(T)

    def rhs(t, q):
        return 0.5 * quat.rate_matrix(wobbling_rates(np.array([t]))[0]) @ q
    sol = solve_ivp(rhs, (0, T[-1]), [1, 0, 0, 0], method='DOP853', rtol=1e-13, atol=1e-13,
                    t_eval=T[::500])
    q = attitude.integrate_orientation(np.array([1.0, 0, 0, 0]), T, omega, integrator)
    error_deg = np.degrees(quat.angle_between(q[::500], sol.y.T))
    assert error_deg.max() < 1e-5


def test_uses_each_samples_own_time_step():
    """Irregular stamps: integrating over the true steps gives the true angle."""
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.5e-4, 1.5e-4, size=20_000))
    rate = 5.0  # rad/s about z
    q = attitude.integrate_orientation(np.array([1.0, 0, 0, 0]), t,
                                       np.tile([0, 0, rate], (t.size, 1)))
    yaw = np.unwrap(quat.to_rpy(q)[:, 2])
    np.testing.assert_allclose(yaw, rate * (t - t[0]), atol=1e-10)


def test_matches_scipy_rotation_composition_of_steps():
    """exp integrator of a piecewise-constant rate equals scipy's rotvec composition."""
    rng = np.random.default_rng(5)
    omega = np.repeat(rng.normal(size=(50, 3)), 2, axis=0)     # constant over pairs
    t = np.arange(100) / 100.0
    q = attitude.integrate_orientation(np.array([1.0, 0, 0, 0]), t, omega, 'exp')
    rotation = Rotation.identity()
    for k in range(99):
        phi = 0.01 * 0.5 * (omega[k] + omega[k + 1])
        phi = phi + (0.01 ** 2 / 12) * np.cross(omega[k], omega[k + 1])
        rotation = rotation * Rotation.from_rotvec(phi)
    assert quat.angle_between(q[-1], rotation.as_quat()[[3, 0, 1, 2]]) < 1e-12


@pytest.mark.parametrize('integrator', attitude.INTEGRATORS)
def test_streaming_equals_offline(integrator):
    omega = wobbling_rates(T[:10_000])
    q0 = quat.from_rpy(0.3, -0.1, 0.2)
    offline = attitude.integrate_orientation(q0, T[:10_000], omega, integrator)
    stream = attitude.AttitudeIntegrator(q0, integrator)
    edges = [0, 1, 2, 500, 501, 4000, 9999, 10_000]
    pieces = [stream.push(T[a:b], omega[a:b]) for a, b in itertools.pairwise(edges)]
    np.testing.assert_allclose(np.concatenate(pieces), offline, atol=1e-13)


def test_unknown_integrator_is_an_error():
    with pytest.raises(RolloverError, match="integrator must be one of rk4, exp"):
        attitude.integrate_orientation(np.array([1.0, 0, 0, 0]), T[:3], np.zeros((3, 3)), 'euler')


@pytest.mark.parametrize('count', [1, 2, 7, 32, 33, 100, attitude.SEQUENTIAL_STEPS,
                                   attitude.SEQUENTIAL_STEPS + 1, 1000, 5000])
def test_prefix_products_equal_the_products_one_by_one(count):
    """Both ways of forming the running products (one after another up to
    SEQUENTIAL_STEPS steps, the blocked scan above) against quat.multiply in a loop (and
    against scipy's composition of the same rotations); one after another, bit for bit."""
    rng = np.random.default_rng(count)
    steps = np.hstack([np.ones((count, 1)), 0.02 * rng.normal(size=(count, 3))])
    expected = np.empty_like(steps)
    expected[0] = steps[0]
    for k in range(1, count):
        expected[k] = quat.multiply(expected[k - 1], steps[k])
    got = attitude.prefix_products(steps)
    if count <= attitude.SEQUENTIAL_STEPS:
        np.testing.assert_array_equal(got, expected)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    unit = expected / np.linalg.norm(expected, axis=1, keepdims=True)
    composed = Rotation.from_quat(steps[:, [1, 2, 3, 0]])
    running = [composed[0]]
    for k in range(1, min(count, 50)):
        running.append(running[-1] * composed[k])
    angle = (Rotation.concatenate(running).inv()
             * Rotation.from_quat(unit[:len(running), [1, 2, 3, 0]])).magnitude()
    assert angle.max() < 1e-12


def test_blocked_scan_equals_the_products_one_by_one(monkeypatch):
    """The blocked scan (forced for every count) against the one-by-one products."""
    monkeypatch.setattr(attitude, 'SEQUENTIAL_STEPS', 0)
    rng = np.random.default_rng(3)
    for count in (33, 64, 65, 1000, 1025, 4097):
        steps = np.hstack([np.ones((count, 1)), 0.02 * rng.normal(size=(count, 3))])
        one_by_one = attitude._sequential_products(steps.T.copy()).T
        np.testing.assert_allclose(attitude.prefix_products(steps), one_by_one, rtol=0,
                                   atol=1e-12)
