"""Per-joint tracking metrics of one closed-loop run (paper Sec. 4), from sampled arrays.

Pure numpy: no rclpy, no bag reading (:mod:`twin_analysis.analysis` turns bags into the
arrays used here). Every metric is an array of shape (6,), one value per joint, in SI
units (s, rad, rad/s, %). A metric that is not defined for a run (an empty window, a joint
that does not move) is ``nan``; a response that never settles is ``inf``.

Notation (all per joint i, sampled at t_k):

* tracking error e = q_d − q, velocity error ė = q̇_d − q̇ (paper eq. 7);
* the step of the point-to-point motion Δ = q_f − q_0 with q_0 = q(t_0), the measured
  start, and q_f = q_d(t_end), the target (the quintic holds it after the motion ends at
  t_m);
* the *undisturbed span* [t_0, t_u): the whole run, or up to the disturbance start t_d;
* the *steady window* W = [t_s, t_end]: by default t_s = min(t_m + 1 s, (t_m + t_end)/2),
  i.e. [t_m + 1 s, t_end] for runs long enough and the second half of the rest otherwise.
"""

import numpy as np

SETTLING_BAND = 0.02  # 2 % of |Δ| around q_f
TRANSIENT_MARGIN_S = 0.5  # transient window [t_0, t_m + 0.5 s]
STEADY_DELAY_S = 1.0  # steady window starts 1 s after the motion ends
VELOCITY_EARLY_S = 1.0  # "within the first 1 s" of the run
CONVERGENCE_FRACTION = 0.1  # |e| below 10 % of its transient peak ...
CONVERGENCE_FLOOR_RAD = 1e-3  # ... but never below 1 mrad
BAND_FRACTION = 0.1  # disturbance band: 10 % of the peak deviation ...
BAND_FLOOR_RAD = 1e-3  # ... but never below 1 mrad
LAST_WINDOW_S = 1.0  # "post-transient": the last second of the run
END_WINDOW_S = 0.1  # the end offset: mean over the last 0.1 s

METRIC_UNITS = {
    'settling_time_s': 's',
    'overshoot_percent': '%',
    'steady_pp_rad': 'rad',
    'transient_peak_error_rad': 'rad',
    'steady_error_amplitude_rad': 'rad',
    'steady_error_half_pp_rad': 'rad',
    'velocity_error_peak_rad_s': 'rad/s',
    'velocity_error_peak_1s_rad_s': 'rad/s',
    'steady_velocity_error_amplitude_rad_s': 'rad/s',
    'convergence_time_s': 's',
    'steady_offset_rad': 'rad',
    'disturbance_response_rad': 'rad',
    'disturbance_peak_deviation_rad': 'rad',
    'disturbance_band_reentry_s': 's',
    'disturbance_last_second_amplitude_rad': 'rad',
    'disturbance_end_offset_rad': 'rad',
}


class MetricsError(ValueError):
    """Arrays of a run have the wrong shape, are not increasing in time, or a window is bad."""


def _check(t, q, q_des, qd, qd_des):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise MetricsError(f't: expected a 1-D array of at least 2 samples, found shape {t.shape}')
    if not np.all(np.diff(t) > 0):
        raise MetricsError(
            't: expected strictly increasing sample times, found a non-increasing step'
        )
    arrays = []
    for name, a in (('q', q), ('q_des', q_des), ('qd', qd), ('qd_des', qd_des)):
        a = np.asarray(a, dtype=float)
        if a.shape != (t.size, 6):
            raise MetricsError(f'{name}: expected shape ({t.size}, 6), found {a.shape}')
        arrays.append(a)
    return t, *arrays


def _last_exit_time(t: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """Per column: the first t_k after which ``outside`` is False for good.

    t_0 if never outside; ``inf`` if outside at the last sample.
    """
    out = np.full(outside.shape[1], t[0])
    for j in range(outside.shape[1]):
        idx = np.flatnonzero(outside[:, j])
        if idx.size == 0:
            continue
        out[j] = np.inf if idx[-1] == t.size - 1 else t[idx[-1] + 1]
    return out


def _window_max(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    if not np.any(mask):
        return np.full(values.shape[1], np.nan)
    return np.max(values[mask], axis=0)


def _window_pp(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    if not np.any(mask):
        return np.full(values.shape[1], np.nan)
    return np.ptp(values[mask], axis=0)


def default_steady_window(motion_end_s: float, t_end_s: float) -> tuple[float, float]:
    """The default steady window [t_s, t_end] with t_s = min(t_m + 1 s, (t_m + t_end)/2)."""
    return min(motion_end_s + STEADY_DELAY_S, 0.5 * (motion_end_s + t_end_s)), t_end_s


def joint_metrics(
    t,
    q,
    q_des,
    qd,
    qd_des,
    *,
    motion_end_s: float,
    disturbance_start_s: float | None = None,
    steady_window_s: tuple[float, float] | None = None,
) -> dict[str, np.ndarray]:
    """Tracking metrics per joint of one run.

    Parameters
    ----------
    t : (n,) array
        Sample times t_k [s], strictly increasing (the lockstep ticks k·Ts).
    q, q_des : (n, 6) arrays
        Measured and desired link positions [rad].
    qd, qd_des : (n, 6) arrays
        Measured and desired link velocities [rad/s].
    motion_end_s : float
        t_m [s], the end of the point-to-point motion (the desired velocity is 0 after it).
    disturbance_start_s : float, optional
        t_d [s], the start of an external torque. Step metrics (settling, overshoot,
        transient peak, convergence) use only [t_0, t_d); the disturbance metrics need it.
    steady_window_s : (float, float), optional
        [t_s, t_e] of the steady window W [s]; default ``default_steady_window``.

    Returns
    -------
    dict of str to (6,) arrays
        ``settling_time_s`` [s]
            T_s = min{τ : |q(t) − q_f| ≤ 0.02 |Δ| for all t ≥ τ in the undisturbed
            span}, measured from t_0 (the run starts with the motion); ``inf`` if q is
            outside the band at the end of the span, ``nan`` if Δ = 0.
        ``overshoot_percent`` [%]
            M_p = 100 · max(0, max_t sign(Δ)(q − q_f)) / |Δ| over the undisturbed span:
            how far q goes beyond the target in the direction of motion. For a second-order
            step response M_p = 100 exp(−ζπ/√(1−ζ²)).
        ``steady_pp_rad`` [rad]
            max_W q − min_W q, the peak-to-peak position fluctuation (the paper's
            "steady-state peak-to-peak amplitude", 0.040–0.080 rad conventional).
        ``transient_peak_error_rad`` [rad]
            max |e| over [t_0, min(t_m + 0.5 s, t_d)).
        ``steady_error_amplitude_rad`` [rad]
            max_W |e|, the steady error amplitude (the paper's "steady-state error
            amplitudes", 0.04–0.10 rad conventional); the conservative reading, which
            includes a constant offset.
        ``steady_error_half_pp_rad`` [rad]
            (max_W e − min_W e)/2, the oscillation part alone.
        ``steady_offset_rad`` [rad]
            mean_W e, the signed constant part (an offset the integral has not removed).
        ``velocity_error_peak_rad_s`` [rad/s]
            max |ė| over the whole run.
        ``velocity_error_peak_1s_rad_s`` [rad/s]
            max |ė| over [t_0, t_0 + 1 s] (paper: "within the first 0.5–1 s").
        ``steady_velocity_error_amplitude_rad_s`` [rad/s]
            max_W |ė|.
        ``convergence_time_s`` [s]
            min{τ : |e(t)| < ε for all t ≥ τ in the undisturbed span} with
            ε = max(0.1 · transient peak, 1e-3 rad); ``inf`` if never.
        ``disturbance_response_rad`` [rad]
            (max q − min q)/2 over [t_d, t_end]: the ± amplitude of the response to the
            disturbance, as the paper's "±0.02–0.04 rad" at joint 2; ``nan`` without t_d.
        ``disturbance_peak_deviation_rad`` [rad]
            max |q(t) − q(t_d⁻)| over [t_d, t_end], the largest excursion from the
            position just before the disturbance; ``nan`` without t_d.
        ``disturbance_band_reentry_s`` [s]
            min{τ ≥ 0 : |q(t) − q(t_d⁻)| ≤ b for all t ≥ t_d + τ}, b = max(10 % of the
            peak deviation, 1 mrad): how long the transient lasts; ``inf`` if q is outside
            the band at the end.
        ``disturbance_last_second_amplitude_rad`` [rad]
            (max q − min q)/2 over [t_end − 1 s, t_end] (from t_d if later): what
            oscillation persists after the transient.
        ``disturbance_end_offset_rad`` [rad]
            mean e over [t_end − 0.1 s, t_end], signed: the offset left at the end.

    Raises
    ------
    MetricsError
        On wrong shapes, non-increasing t, a non-finite t_m, or an inverted steady window.
    """
    t, q, q_des, qd, qd_des = _check(t, q, q_des, qd, qd_des)
    if not np.isfinite(motion_end_s):
        raise MetricsError(f'motion_end_s: expected a finite time [s], found {motion_end_s}')
    t_end = float(t[-1])
    if steady_window_s is None:
        steady_window_s = default_steady_window(motion_end_s, t_end)
    t_s, t_e = (float(v) for v in steady_window_s)
    if not t_s <= t_e:
        raise MetricsError(f'steady_window_s: expected start <= end, found [{t_s}, {t_e}]')
    e = q_des - q
    ed = qd_des - qd
    q_0, q_f = q[0], q_des[-1]
    step = q_f - q_0
    span = np.ones(t.size, dtype=bool) if disturbance_start_s is None else t < disturbance_start_s
    if np.count_nonzero(span) < 2:
        span = np.ones(t.size, dtype=bool)
    ts, qs, es = t[span], q[span], e[span]
    moving = np.abs(step) > 0

    with np.errstate(invalid='ignore', divide='ignore'):
        band = SETTLING_BAND * np.abs(step)
        settling = _last_exit_time(ts, np.abs(qs - q_f) > band)
        settling = np.where(moving, settling, np.nan)
        beyond = np.max(np.sign(step) * (qs - q_f), axis=0)
        overshoot = np.where(moving, 100.0 * np.maximum(beyond, 0.0) / np.abs(step), np.nan)

    transient = ts < motion_end_s + TRANSIENT_MARGIN_S
    transient_peak = _window_max(np.abs(es), transient)
    threshold = np.maximum(CONVERGENCE_FRACTION * transient_peak, CONVERGENCE_FLOOR_RAD)
    convergence = _last_exit_time(ts, np.abs(es) >= threshold)

    steady = (t >= t_s) & (t <= t_e)
    early = t <= t[0] + VELOCITY_EARLY_S
    metrics = {
        'settling_time_s': settling - t[0],
        'overshoot_percent': overshoot,
        'steady_pp_rad': _window_pp(q, steady),
        'transient_peak_error_rad': transient_peak,
        'steady_error_amplitude_rad': _window_max(np.abs(e), steady),
        'steady_error_half_pp_rad': 0.5 * _window_pp(e, steady),
        'velocity_error_peak_rad_s': np.max(np.abs(ed), axis=0),
        'velocity_error_peak_1s_rad_s': _window_max(np.abs(ed), early),
        'steady_velocity_error_amplitude_rad_s': _window_max(np.abs(ed), steady),
        'convergence_time_s': convergence - t[0],
        'steady_offset_rad': np.mean(e[steady], axis=0) if np.any(steady) else np.full(6, np.nan),
    }
    nan6 = np.full(6, np.nan)
    names = (
        'disturbance_response_rad',
        'disturbance_peak_deviation_rad',
        'disturbance_band_reentry_s',
        'disturbance_last_second_amplitude_rad',
        'disturbance_end_offset_rad',
    )
    for name in names:
        metrics[name] = nan6.copy()
    if disturbance_start_s is not None:
        after = t >= disturbance_start_s
        before = np.flatnonzero(~after)
        metrics['disturbance_response_rad'] = 0.5 * _window_pp(q, after)
        if before.size and np.any(after):
            deviation = np.abs(q[after] - q[before[-1]])
            peak = np.max(deviation, axis=0)
            metrics['disturbance_peak_deviation_rad'] = peak
            band = np.maximum(BAND_FRACTION * peak, BAND_FLOOR_RAD)
            t_after = t[after]
            metrics['disturbance_band_reentry_s'] = (
                _last_exit_time(t_after, deviation > band) - t_after[0]
            )
        last = after & (t >= t_end - LAST_WINDOW_S)
        metrics['disturbance_last_second_amplitude_rad'] = 0.5 * _window_pp(q, last)
        end = after & (t >= t_end - END_WINDOW_S)
        if np.any(end):
            metrics['disturbance_end_offset_rad'] = np.mean(e[end], axis=0)
    return metrics


def reduction_percent(conventional, regression) -> np.ndarray:
    """Reduction of a metric by the regression mode, in % of the conventional value.

    r = 100 · (m_conv − m_reg) / m_conv: positive when regression is smaller (better),
    negative when it is larger; ``nan`` where m_conv is 0 or either value is not finite.

    Parameters
    ----------
    conventional, regression : array_like
        The same metric for both controller modes, equal shapes.

    Returns
    -------
    ndarray of float
        r [%], the broadcast shape of the inputs.
    """
    conv = np.asarray(conventional, dtype=float)
    reg = np.asarray(regression, dtype=float)
    with np.errstate(invalid='ignore', divide='ignore'):
        out = 100.0 * (conv - reg) / conv
    return np.where(np.isfinite(conv) & np.isfinite(reg) & (conv != 0), out, np.nan)
