"""twin_analysis.metrics on synthetic signals with known answers."""

import math

import numpy as np
import pytest
from twin_analysis.metrics import (
    MetricsError,
    default_steady_window,
    joint_metrics,
    reduction_percent,
)

DT = 1e-3
STEPS = np.array([0.6, 0.5, -0.4, 0.3, 0.5, 0.4])


def _run(q, q_des, t):
    qd = np.gradient(q, t, axis=0)
    qd_des = np.gradient(q_des, t, axis=0)
    return qd, qd_des


def _step_target(t):
    return np.tile(STEPS, (t.size, 1))


def test_first_order_step_settling_and_no_overshoot():
    tau = 0.2
    t = np.arange(0.0, 3.0 + DT / 2, DT)
    q_des = _step_target(t)
    q = STEPS * (1.0 - np.exp(-t / tau))[:, None]
    qd, qd_des = _run(q, q_des, t)
    m = joint_metrics(t, q, q_des, qd, qd_des, motion_end_s=0.0)
    # |q - q_f| = |Δ| e^(-t/τ) = 0.02 |Δ|  <=>  t = τ ln 50
    np.testing.assert_allclose(m['settling_time_s'], tau * math.log(50.0), atol=1.5 * DT)
    np.testing.assert_array_equal(m['overshoot_percent'], 0.0)
    # transient peak of e = Δ e^(-t/τ) is |Δ| at t = 0
    np.testing.assert_allclose(m['transient_peak_error_rad'], np.abs(STEPS))
    # convergence: |e| < max(0.1 |Δ|, 1 mrad) from t = τ ln 10 on
    np.testing.assert_allclose(m['convergence_time_s'], tau * math.log(10.0), atol=1.5 * DT)
    # steady window [1, 3] s: q moves from Δ(1 - e^-5) to Δ(1 - e^-15)
    expected_pp = np.abs(STEPS) * (math.exp(-5.0) - math.exp(-15.0))
    np.testing.assert_allclose(m['steady_pp_rad'], expected_pp, rtol=1e-3)
    np.testing.assert_allclose(
        m['steady_error_amplitude_rad'], np.abs(STEPS) * math.exp(-5.0), rtol=1e-3
    )
    assert np.all(np.isnan(m['disturbance_response_rad']))


@pytest.mark.parametrize('zeta', [0.2, 0.5, 0.7])
def test_second_order_overshoot_is_analytic(zeta):
    wn = 12.0
    wd = wn * math.sqrt(1.0 - zeta**2)
    t = np.arange(0.0, 4.0 + DT / 2, DT)
    phi = math.acos(zeta)
    y = 1.0 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1.0 - zeta**2)
    q = STEPS * y[:, None]
    q_des = _step_target(t)
    qd, qd_des = _run(q, q_des, t)
    m = joint_metrics(t, q, q_des, qd, qd_des, motion_end_s=0.0)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    np.testing.assert_allclose(m['overshoot_percent'], expected, rtol=1e-4)
    # the 2 % envelope bound: settles no later than ln(50/√(1-ζ²)) / (ζ ω_n)
    bound = math.log(50.0 / math.sqrt(1.0 - zeta**2)) / (zeta * wn)
    assert np.all(m['settling_time_s'] <= bound + DT)
    assert np.all(m['settling_time_s'] > 0.5 * bound)


def test_sine_amplitude_in_steady_window_and_disturbance_response():
    t = np.arange(0.0, 5.0 + DT / 2, DT)
    q_des = _step_target(t)
    amplitude = np.array([0.005, 0.03, 0.02, 0.015, 0.002, 0.001])
    # 4 Hz oscillation about the target, only after t_d = 2 s (the disturbance)
    wiggle = np.where(t >= 2.0, np.sin(2 * math.pi * 4.0 * (t - 2.0)), 0.0)
    q = q_des + amplitude * wiggle[:, None]
    qd, qd_des = _run(q, q_des, t)
    m = joint_metrics(
        t,
        q,
        q_des,
        qd,
        qd_des,
        motion_end_s=0.0,
        disturbance_start_s=2.0,
        steady_window_s=(2.5, 5.0),
    )
    np.testing.assert_allclose(m['steady_pp_rad'], 2 * amplitude, rtol=1e-4)
    np.testing.assert_allclose(m['steady_error_amplitude_rad'], amplitude, rtol=1e-4)
    np.testing.assert_allclose(m['steady_error_half_pp_rad'], amplitude, rtol=1e-4)
    np.testing.assert_allclose(m['disturbance_response_rad'], amplitude, rtol=1e-4)
    np.testing.assert_allclose(m['disturbance_peak_deviation_rad'], amplitude, rtol=1e-4)
    # |ė| = A ω in the steady window (finite differences: small relative error)
    np.testing.assert_allclose(
        m['steady_velocity_error_amplitude_rad_s'], amplitude * 2 * math.pi * 4.0, rtol=1e-3
    )
    # it starts on target (no step): the step metrics are undefined; the undisturbed span
    # has no error, so it has converged from the start
    assert np.all(np.isnan(m['settling_time_s']))
    np.testing.assert_array_equal(m['convergence_time_s'], 0.0)


def test_velocity_error_windows():
    t = np.arange(0.0, 3.0 + DT / 2, DT)
    q_des = np.zeros((t.size, 6))
    qd_des = np.zeros((t.size, 6))
    qd = np.zeros((t.size, 6))
    qd[t.searchsorted(0.5), :] = 2.0  # early spike
    qd[t.searchsorted(2.0), :] = -3.0  # late spike
    m = joint_metrics(t, q_des, q_des, qd, qd_des, motion_end_s=0.0)
    np.testing.assert_array_equal(m['velocity_error_peak_rad_s'], 3.0)
    np.testing.assert_array_equal(m['velocity_error_peak_1s_rad_s'], 2.0)
    # no motion: the step metrics are undefined
    assert np.all(np.isnan(m['settling_time_s']))
    assert np.all(np.isnan(m['overshoot_percent']))


def test_not_settled_is_inf():
    t = np.arange(0.0, 2.0 + DT / 2, DT)
    q_des = _step_target(t)
    q = 0.5 * q_des  # stuck half way
    qd, qd_des = _run(q, q_des, t)
    m = joint_metrics(t, q, q_des, qd, qd_des, motion_end_s=0.0)
    assert np.all(np.isinf(m['settling_time_s']))
    assert np.all(np.isinf(m['convergence_time_s']))


def test_default_steady_window():
    assert default_steady_window(1.5, 5.0) == (2.5, 5.0)
    assert default_steady_window(1.5, 2.5) == (2.0, 2.5)


def test_reduction_percent():
    r = reduction_percent([0.08, 0.04, 0.0, np.inf], [0.03, 0.05, 0.0, 1.0])
    np.testing.assert_allclose(r[:2], [62.5, -25.0])
    assert np.all(np.isnan(r[2:]))


@pytest.mark.parametrize(
    'change, match',
    [
        (lambda a: {**a, 't': a['t'][::-1].copy()}, 'strictly increasing'),
        (lambda a: {**a, 'q': a['q'][:, :5]}, r'q: expected shape \(\d+, 6\), found'),
        (lambda a: {**a, 't': np.zeros(1)}, 'at least 2 samples'),
    ],
)
def test_bad_input_says_expected_and_found(change, match):
    t = np.linspace(0.0, 1.0, 11)
    z = np.zeros((t.size, 6))
    args = change({'t': t, 'q': z, 'q_des': z, 'qd': z, 'qd_des': z})
    with pytest.raises(MetricsError, match=match):
        joint_metrics(**args, motion_end_s=0.5)
    assert issubclass(MetricsError, ValueError)


def test_inverted_window_and_bad_motion_end():
    t = np.linspace(0.0, 1.0, 11)
    z = np.zeros((t.size, 6))
    with pytest.raises(MetricsError, match='start <= end'):
        joint_metrics(t, z, z, z, z, motion_end_s=0.5, steady_window_s=(0.9, 0.1))
    with pytest.raises(MetricsError, match='motion_end_s: expected a finite'):
        joint_metrics(t, z, z, z, z, motion_end_s=math.nan)


def test_disturbance_phenomena_are_separated():
    """A decaying excursion after t_d plus a small persistent sine and an offset: the peak, the
    band re-entry time, the last-second amplitude and the end offset each measure one part."""
    t = np.arange(0.0, 5.0, 1e-3)
    q_des = np.zeros((t.size, 6))
    peak, tau, sine, offset = 0.05, 0.2, 2e-4, 3e-4
    after = np.clip(t - 2.0, 0.0, None)
    dev = np.where(t >= 2.0, peak * np.exp(-after / tau) * (after > 0), 0.0)
    dev = np.where(
        t >= 2.0,
        dev + offset * (1 - np.exp(-after / tau)) + sine * np.sin(2 * np.pi * 10.0 * after),
        0.0,
    )
    q = np.repeat(dev[:, None], 6, axis=1)
    zeros = np.zeros_like(q)
    m = joint_metrics(t, q, q_des, zeros, zeros, motion_end_s=0.0, disturbance_start_s=2.0)
    np.testing.assert_allclose(m['disturbance_peak_deviation_rad'], peak, rtol=0.02)
    # |dev| <= 0.1 peak from tau ln(10 peak / (peak + ...)) on: about tau ln 10
    reentry = m['disturbance_band_reentry_s']
    assert np.all(np.abs(reentry - tau * np.log(10.0)) < 0.03)
    np.testing.assert_allclose(m['disturbance_last_second_amplitude_rad'], sine, rtol=0.05)
    # e = q_d - q: the offset left at the end is -offset (0.1 s is one period of the 10 Hz sine)
    np.testing.assert_allclose(m['disturbance_end_offset_rad'], -offset, atol=2e-5)
    # without a disturbance start all of them are undefined
    m0 = joint_metrics(t, q, q_des, zeros, zeros, motion_end_s=0.0)
    for name in (
        'disturbance_band_reentry_s',
        'disturbance_last_second_amplitude_rad',
        'disturbance_end_offset_rad',
    ):
        assert np.all(np.isnan(m0[name]))
    np.testing.assert_allclose(m0['steady_offset_rad'], np.mean(-q[t >= 1.0], axis=0))
