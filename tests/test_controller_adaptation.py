"""The regression compensation's pure parts (paper eqs. 20, 21, 23): regressor, torque, and the
discrete sigma-modification law with dead zone, against hand computation and its closed forms."""

import numpy as np
import pytest
from twin_controller.adaptation import (
    N_REGRESSORS,
    regression_torque,
    regressor,
    sigma_dead_zone_step,
    update_fixed_point,
)

TS = 1e-3
OMEGA1, OMEGA2, ZETA = 410.12, 458.44, 0.01
GAMMA = np.array([2.0, 0.5, 3.0, 1e-7, 2e-7, 0.25, 0.125])


def _hand_step(theta, phi, e, gamma, sigma, delta, ts):
    """Eq. (23) written out element by element in plain Python floats."""
    out = []
    for i in range(len(e)):
        row = []
        for j in range(N_REGRESSORS):
            g = gamma[i][j] if np.ndim(gamma) == 2 else gamma[j] if np.ndim(gamma) == 1 else gamma
            value = (1.0 - ts * sigma) * theta[i][j]
            if abs(e[i]) > delta:
                value += ts * g * phi[i][j] * e[i]
            row.append(value)
        out.append(row)
    return np.array(out)


def test_regressor_is_eq_20():
    qdd = np.array([1.0, -2.0, 0.5, 0.0, 3.0, -1.5])
    e = np.array([0.01, -0.02, 0.0, 0.3, -1e-4, 2e-3])
    ed = np.array([0.1, 0.2, -0.3, 0.0, 1.0, -2.0])
    phi = regressor(qdd, e, ed, OMEGA1, OMEGA2, ZETA)
    for i in range(6):
        expected = [
            qdd[i],
            ed[i],
            e[i],
            OMEGA1**2 * e[i],
            OMEGA2**2 * e[i],
            2 * ZETA * OMEGA1 * ed[i],
            2 * ZETA * OMEGA2 * ed[i],
        ]
        np.testing.assert_allclose(phi[i], expected, rtol=1e-15, atol=0)
    theta = np.arange(42, dtype=float).reshape(6, 7) / 10
    np.testing.assert_allclose(
        regression_torque(phi, theta), (phi * theta).sum(axis=1), rtol=1e-14
    )


@pytest.mark.parametrize(
    'gamma',
    [GAMMA, 0.7, np.outer(np.linspace(0.5, 2.0, 6), GAMMA)],
    ids=['diagonal', 'scalar', 'per-joint'],
)
def test_hand_computed_steps_to_machine_precision(gamma):
    rng = np.random.default_rng(3)
    theta = rng.normal(size=(6, 7))
    sigma, delta = 2.5, 0.01
    for _ in range(5):
        e = rng.normal(scale=0.02, size=6)
        e[0] = delta  # exactly on the threshold: not adapting (strict >)
        e[1] = -0.5 * delta  # inside: leakage only
        phi = regressor(rng.normal(size=6), e, rng.normal(size=6), OMEGA1, OMEGA2, ZETA)
        expected = _hand_step(theta.tolist(), phi.tolist(), e.tolist(), gamma, sigma, delta, TS)
        adapting = np.zeros(6, dtype=bool)
        got = sigma_dead_zone_step(theta, phi, e, gamma, sigma, delta, TS, adapting=adapting)
        np.testing.assert_allclose(got, expected, rtol=2e-15, atol=1e-15)
        np.testing.assert_array_equal(adapting, np.abs(e) > delta)
        assert not adapting[0] and not adapting[1]
        theta = got


def test_in_place_update_equals_out_of_place():
    rng = np.random.default_rng(5)
    theta = rng.normal(size=(6, 7))
    e = rng.normal(scale=0.1, size=6)
    phi = regressor(rng.normal(size=6), e, rng.normal(size=6), OMEGA1, OMEGA2, ZETA)
    expected = sigma_dead_zone_step(theta, phi, e, GAMMA, 1.0, 1e-3, TS)
    work = (np.empty(6), np.empty((6, 7)))
    same = sigma_dead_zone_step(theta, phi, e, GAMMA, 1.0, 1e-3, TS, out=theta, work=work)
    assert same is theta
    np.testing.assert_array_equal(theta, expected)


def test_inside_the_dead_zone_only_the_leakage_acts():
    theta0 = np.full((6, 7), 3.0)
    e = np.full(6, 0.9e-3)
    phi = regressor(np.ones(6), e, np.ones(6), OMEGA1, OMEGA2, ZETA)
    theta = theta0.copy()
    n, sigma = 500, 4.0
    for _ in range(n):
        theta = sigma_dead_zone_step(theta, phi, e, GAMMA, sigma, 1e-3, TS)
    np.testing.assert_allclose(theta, theta0 * (1 - TS * sigma) ** n, rtol=1e-12)
    # and with sigma = 0 nothing moves at all
    frozen = sigma_dead_zone_step(theta0, phi, e, GAMMA, 0.0, 1e-3, TS)
    np.testing.assert_array_equal(frozen, theta0)


def test_constant_error_converges_to_the_bound_with_sigma_and_drifts_without():
    e = np.array([0.05, -0.02, 0.01, 0.2, -0.1, 0.03])
    phi = regressor(np.linspace(-1, 1, 6), e, 0.5 * e, OMEGA1, OMEGA2, ZETA)
    sigma, n = 2.0, 5000
    bound = update_fixed_point(phi, e, GAMMA, sigma)
    np.testing.assert_allclose(bound, GAMMA * phi * e[:, None] / sigma, rtol=1e-15)
    theta = np.zeros((6, 7))
    for _ in range(n):
        theta = sigma_dead_zone_step(theta, phi, e, GAMMA, sigma, 1e-3, TS)
    # closed form of the linear recursion: theta_k = (1 - (1 - Ts sigma)^k) theta*
    np.testing.assert_allclose(theta, (1 - (1 - TS * sigma) ** n) * bound, rtol=1e-10)
    for _ in range(20000):
        theta = sigma_dead_zone_step(theta, phi, e, GAMMA, sigma, 1e-3, TS)
    np.testing.assert_allclose(theta, bound, rtol=1e-8)  # at the fixed point
    assert np.all(np.abs(theta) <= np.abs(bound) * (1 + 1e-12))

    drift = np.zeros((6, 7))
    for k in range(1, 3001):
        drift = sigma_dead_zone_step(drift, phi, e, GAMMA, 0.0, 1e-3, TS)
        if k in (1000, 3000):
            np.testing.assert_allclose(drift, k * TS * GAMMA * phi * e[:, None], rtol=1e-11)
    # sigma = 0: linear growth without bound (parameter drift); the leakage is what bounds
    assert np.all(np.abs(drift[:, :3]) > np.abs(bound[:, :3]) * 2)
    with pytest.raises(ValueError, match='sigma: expected > 0'):
        update_fixed_point(phi, e, GAMMA, 0.0)
