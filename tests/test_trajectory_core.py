"""trajectory cores: quintic polynomials (paper eqs. (1)-(6)), the multi-waypoint reference,
time scaling, and the validation of the ``reference.*`` parameters."""

from conftest import PAPER_PARAMS, ROOT
import numpy as np
import pytest
from trajectory.quintic import (
    QuinticError,
    derivative_coefficients,
    min_jerk_spline_derivatives,
    peak_magnitudes,
    polynomial_derivatives,
    quintic_coefficients,
    rest_to_rest_duration,
    shortest_duration,
)
from trajectory.reference import (
    ReferenceConfig,
    ReferenceConfigError,
    ReferenceGenerator,
    seconds_from_stamp,
)
from twin_common.params_file import ParamsError, read_node_params

REFERENCE_YAML = ROOT / 'ws/src/trajectory/config/reference.yaml'
TARGET = np.array([0.6, 0.5, -0.4, 0.3, 0.5, 0.4])
V_MAX = np.array([1.0, 0.8, 1.2, 1.5, 2.0, 2.0])
A_MAX = np.array([3.0, 2.0, 4.0, 5.0, 6.0, 8.0])
RNG_SEED = 20260211


def _path(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.uniform(-0.6, 0.6, (n, 6)), axis=0)


def _given_states(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.4, 0.4, (n, 6)), rng.uniform(-1.0, 1.0, (n, 6))


def _generators() -> dict[str, ReferenceGenerator]:
    q = _path(5)
    qd, qdd = _given_states(5)
    times = np.array([0.7, 1.3, 0.4, 1.0])
    return {
        'paper_point_to_point': ReferenceGenerator(
            ReferenceConfig(np.vstack([np.zeros(6), TARGET]), segment_times_s=[1.5])
        ),
        'spline': ReferenceGenerator(ReferenceConfig(q, segment_times_s=times, start_time_s=0.25)),
        'given': ReferenceGenerator(
            ReferenceConfig(
                q,
                segment_times_s=times,
                waypoint_velocities_rad_s=qd,
                waypoint_accelerations_rad_s2=qdd,
            )
        ),
        'spline_time_scaled': ReferenceGenerator(
            ReferenceConfig(q, max_velocity_rad_s=V_MAX, max_acceleration_rad_s2=A_MAX)
        ),
        'given_time_scaled': ReferenceGenerator(
            ReferenceConfig(
                q,
                max_velocity_rad_s=V_MAX,
                max_acceleration_rad_s2=A_MAX,
                waypoint_velocities_rad_s=0.3 * qd,
                waypoint_accelerations_rad_s2=0.3 * qdd,
            )
        ),
    }


GENERATORS = _generators()


# -- quintic polynomials --------------------------------------------------------------------


@pytest.mark.parametrize('seed', range(5))
def test_quintic_meets_arbitrary_boundary_conditions_exactly(seed):
    rng = np.random.default_rng(seed)
    start, end = rng.normal(size=(3, 6)), rng.normal(size=(3, 6))
    T = rng.uniform(0.2, 3.0)
    c = quintic_coefficients(*start, *end, T)
    assert c.shape == (6, 6)
    np.testing.assert_allclose(polynomial_derivatives(c, 0.0, 2), start, rtol=0, atol=1e-12)
    np.testing.assert_allclose(polynomial_derivatives(c, T, 2), end, rtol=0, atol=1e-12)


def test_rest_to_rest_quintic_is_the_papers_point_to_point_polynomial():
    # Eqs. (4)-(6): q = q0 + h (10 s^3 - 15 s^4 + 6 s^5), s = t / tf.
    h, T = TARGET, 1.5
    c = quintic_coefficients(0.1, 0, 0, 0.1 + h, 0, 0, T)
    expected = np.column_stack(
        [np.full(6, 0.1), np.zeros(6), np.zeros(6), 10 * h / T**3, -15 * h / T**4, 6 * h / T**5]
    )
    np.testing.assert_allclose(c, expected, rtol=1e-14, atol=1e-15)
    peak_v, peak_a = peak_magnitudes(c, T)
    np.testing.assert_allclose(peak_v, 15 / 8 * np.abs(h) / T, rtol=1e-12)
    np.testing.assert_allclose(peak_a, 10 / np.sqrt(3) * np.abs(h) / T**2, rtol=1e-12)


@pytest.mark.parametrize('seed', range(5))
def test_exact_peaks_bound_dense_samples_and_are_attained(seed):
    rng = np.random.default_rng(seed)
    T = rng.uniform(0.3, 2.0)
    c = quintic_coefficients(*rng.normal(size=(6, 6)), T)
    peak_v, peak_a = peak_magnitudes(c, T)
    tau = np.linspace(0, T, 20001)[:, None]
    _, v, a = polynomial_derivatives(c, tau, 2)
    assert np.all(np.abs(v).max(axis=0) <= peak_v * (1 + 1e-12))
    assert np.all(np.abs(a).max(axis=0) <= peak_a * (1 + 1e-12))
    np.testing.assert_allclose(np.abs(v).max(axis=0), peak_v, rtol=1e-6)
    np.testing.assert_allclose(np.abs(a).max(axis=0), peak_a, rtol=1e-6)


def test_derivative_coefficients_differentiate_term_by_term():
    c = np.arange(1.0, 7.0)
    d = derivative_coefficients(c, 3)
    np.testing.assert_array_equal(d[1], [2, 6, 12, 20, 30, 0])
    np.testing.assert_array_equal(d[3], [6 * 4, 24 * 5, 60 * 6, 0, 0, 0])


def test_search_agrees_with_the_rest_to_rest_closed_form():
    h = TARGET

    def feasible(T):
        peak_v, peak_a = peak_magnitudes(quintic_coefficients(0, 0, 0, h, 0, 0, T), T)
        return bool(np.all(peak_v <= V_MAX) and np.all(peak_a <= A_MAX))

    closed = rest_to_rest_duration(h, V_MAX, A_MAX)
    expected = np.max(
        np.maximum(15 * np.abs(h) / (8 * V_MAX), np.sqrt(10 * np.abs(h) / (np.sqrt(3) * A_MAX)))
    )
    assert closed == pytest.approx(expected, rel=1e-15)
    assert shortest_duration(feasible, 1e-3, 1e3) == pytest.approx(closed, rel=1e-8)


def test_search_reports_limits_that_cannot_be_met():
    with pytest.raises(QuinticError, match='no value in'):
        shortest_duration(lambda T: False, 0.1, 10.0)


def test_spline_with_two_waypoints_is_the_point_to_point_quintic():
    qd, qdd = min_jerk_spline_derivatives(np.vstack([np.zeros(6), TARGET]), [1.5])
    np.testing.assert_array_equal(qd, 0)
    np.testing.assert_array_equal(qdd, 0)


def test_spline_is_c4_and_has_less_jerk_than_rest_at_every_waypoint():
    gen = GENERATORS['spline']
    c, T = gen.coefficients, gen.segment_times_s[:, None]
    end = polynomial_derivatives(c[:-1], T[:-1], 4)
    start = polynomial_derivatives(c[1:], 0.0, 4)
    scale = np.abs(start).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(end / scale, start / scale, rtol=0, atol=1e-11)
    # Minimum integrated squared jerk: stopping at every waypoint costs more.
    stop = ReferenceGenerator(
        ReferenceConfig(
            gen.config.waypoints_rad,
            segment_times_s=gen.segment_times_s,
            waypoint_velocities_rad_s=np.zeros_like(gen.config.waypoints_rad),
        )
    )
    t = np.linspace(gen.start_time_s, gen.end_time_s, 40001)
    t_stop = t - gen.start_time_s
    assert (np.sum(gen.jerk(t) ** 2, axis=0) < np.sum(stop.jerk(t_stop) ** 2, axis=0)).all()


# -- the reference generator ----------------------------------------------------------------


@pytest.mark.parametrize('name', GENERATORS)
def test_waypoints_are_met_exactly_and_joined_c2(name):
    gen = GENERATORS[name]
    q, qd, qdd = gen.sample(gen.knot_times_s)
    np.testing.assert_allclose(q, gen.config.waypoints_rad, rtol=0, atol=1e-12)
    inner = slice(0, -1)  # the last knot starts the hold at rest
    np.testing.assert_allclose(qd[inner], gen.knot_velocities_rad_s[inner], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        qdd[inner], gen.knot_accelerations_rad_s2[inner], rtol=0, atol=1e-12
    )
    if gen.config.waypoint_velocities_rad_s is not None:
        np.testing.assert_array_equal(
            gen.knot_velocities_rad_s, gen.config.waypoint_velocities_rad_s
        )
    # Left limits at every knot: each segment at its end equals the next state exactly.
    left = polynomial_derivatives(gen.coefficients, gen.segment_times_s[:, None], 2)
    right = np.stack(
        [gen.config.waypoints_rad, gen.knot_velocities_rad_s, gen.knot_accelerations_rad_s2]
    )[:, 1:]
    np.testing.assert_allclose(left, right, rtol=0, atol=1e-12)
    if np.all(gen.knot_velocities_rad_s[[0, -1]] == 0) and np.all(
        gen.knot_accelerations_rad_s2[[0, -1]] == 0
    ):
        # At rest at both ends: the hold joins continuously as well.
        before = gen.derivatives(gen.start_time_s - 1e-3, 2)
        after = gen.derivatives(gen.end_time_s + 1e-3, 2)
        np.testing.assert_allclose(before, gen.derivatives(gen.start_time_s, 2), atol=1e-12)
        np.testing.assert_allclose(after, left[:, -1], rtol=0, atol=1e-12)


@pytest.mark.parametrize('name', GENERATORS)
def test_analytic_derivatives_match_finite_differences(name):
    gen = GENERATORS[name]
    rng = np.random.default_rng(RNG_SEED)
    h = 1e-5
    t = rng.uniform(gen.start_time_s - 0.2, gen.end_time_s + 0.2, 400)
    gap = np.abs(t[:, None] - gen.knot_times_s[None, :]).min(axis=1)
    t = t[gap > 10 * h]  # derivatives of order >= 3 jump at knots
    d = gen.derivatives(t, 3)
    plus, minus = gen.derivatives(t + h, 3), gen.derivatives(t - h, 3)
    fd = (plus - minus) / (2 * h)
    for k in range(3):
        scale = max(1.0, np.abs(d[k + 1]).max())
        np.testing.assert_allclose(fd[k], d[k + 1], rtol=0, atol=1e-7 * scale)


def test_holds_the_end_waypoints_at_rest_outside_the_motion():
    gen = GENERATORS['spline']
    t = np.array([-5.0, 0.0, 0.2499, gen.end_time_s, gen.end_time_s + 100.0])
    q, qd, qdd = gen.sample(t)
    np.testing.assert_array_equal(q[:3], np.broadcast_to(gen.config.waypoints_rad[0], (3, 6)))
    np.testing.assert_array_equal(q[3:], np.broadcast_to(gen.config.waypoints_rad[-1], (2, 6)))
    np.testing.assert_array_equal(qd, 0)
    np.testing.assert_array_equal(qdd, 0)
    np.testing.assert_array_equal(gen.jerk(t), 0)


def test_sampling_is_vectorised_and_scalar_calls_agree_bitwise():
    gen = GENERATORS['given']
    t = np.linspace(-0.5, gen.end_time_s + 0.5, 301)
    q, qd, qdd = gen.sample(t)
    assert q.shape == qd.shape == qdd.shape == (301, 6)
    assert gen.sample(t.reshape(7, 43))[0].shape == (7, 43, 6)
    scalar = np.array([np.stack(gen.sample(x)) for x in t])
    np.testing.assert_array_equal(scalar, np.stack([q, qd, qdd], axis=1))
    with pytest.raises(ValueError, match='finite'):
        gen.sample(np.nan)


def test_all_joints_share_the_segment_times():
    gen = GENERATORS['paper_point_to_point']
    t = np.linspace(0, 1.5, 3001)
    q, _, _ = gen.sample(t)
    # Rest-to-rest: every joint follows the same normalised profile (synchronised).
    np.testing.assert_allclose(
        q / TARGET, np.broadcast_to((q / TARGET)[:, :1], q.shape), rtol=0, atol=1e-12
    )


def test_seconds_from_stamp_is_correctly_rounded():
    k = np.arange(0, 200_000, 7)
    ns = k * 1_000_000
    sec, nanosec = np.divmod(ns, 1_000_000_000)
    np.testing.assert_array_equal(seconds_from_stamp(sec, nanosec), ns / 1e9)
    assert seconds_from_stamp(3, 500_000_000) == 3.5


# -- time scaling ---------------------------------------------------------------------------


def _dense_peaks(gen: ReferenceGenerator) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(gen.start_time_s, gen.end_time_s, 200001)
    _, qd, qdd = gen.sample(t)
    return np.abs(qd).max(axis=0), np.abs(qdd).max(axis=0)


def _violates(gen: ReferenceGenerator, times: np.ndarray) -> bool:
    config = gen.config
    shrunk = ReferenceConfig(
        config.waypoints_rad,
        segment_times_s=times,
        waypoint_velocities_rad_s=config.waypoint_velocities_rad_s,
        waypoint_accelerations_rad_s2=config.waypoint_accelerations_rad_s2,
    )
    peak_v, peak_a = peak_magnitudes(ReferenceGenerator(shrunk).coefficients, times[:, None])
    return bool(np.any(peak_v > V_MAX) or np.any(peak_a > A_MAX))


def test_point_to_point_time_scaling_is_the_closed_form_and_minimal():
    gen = ReferenceGenerator(
        ReferenceConfig(
            np.vstack([np.zeros(6), TARGET]),
            max_velocity_rad_s=V_MAX,
            max_acceleration_rad_s2=A_MAX,
        )
    )
    T = gen.segment_times_s[0]
    assert T == pytest.approx(rest_to_rest_duration(TARGET, V_MAX, A_MAX), rel=1e-12)
    peak_v, peak_a = _dense_peaks(gen)
    assert np.all(peak_v <= V_MAX * (1 + 1e-9)) and np.all(peak_a <= A_MAX * (1 + 1e-9))
    assert np.max(np.maximum(peak_v / V_MAX, peak_a / A_MAX)) == pytest.approx(1, abs=1e-6)
    assert _violates(gen, np.array([0.99 * T]))


@pytest.mark.parametrize('name', ['spline_time_scaled', 'given_time_scaled'])
def test_time_scaled_paths_respect_the_limits(name):
    gen = GENERATORS[name]
    peak_v, peak_a = _dense_peaks(gen)
    assert np.all(peak_v <= V_MAX * (1 + 1e-9)), peak_v / V_MAX
    assert np.all(peak_a <= A_MAX * (1 + 1e-9)), peak_a / A_MAX
    np.testing.assert_allclose(gen.peak_velocity_rad_s, peak_v, rtol=1e-6)
    np.testing.assert_allclose(gen.peak_acceleration_rad_s2, peak_a, rtol=1e-6)


def test_spline_time_scaling_is_minimal_for_its_proportions():
    gen = GENERATORS['spline_time_scaled']
    assert _violates(gen, 0.99 * gen.segment_times_s)
    assert not _violates(gen, gen.segment_times_s * (1 + 1e-9))


def test_given_state_time_scaling_is_minimal_per_segment():
    gen = GENERATORS['given_time_scaled']
    for i in range(gen.segment_times_s.size):
        times = gen.segment_times_s.copy()
        times[i] *= 0.99
        assert _violates(gen, times), f'segment {i} could be 1 % shorter'


@pytest.mark.parametrize(
    'limits', [{'max_velocity_rad_s': V_MAX}, {'max_acceleration_rad_s2': A_MAX}]
)
def test_time_scaling_with_one_kind_of_limit(limits):
    gen = ReferenceGenerator(ReferenceConfig(_path(4), **limits))
    peak = (
        gen.peak_velocity_rad_s
        if 'max_velocity_rad_s' in limits
        else (gen.peak_acceleration_rad_s2)
    )
    limit = next(iter(limits.values()))
    assert np.max(peak / limit) == pytest.approx(1.0, rel=1e-9)


def test_explicit_times_that_meet_the_limits_are_kept():
    scaled = GENERATORS['spline_time_scaled']
    kept = ReferenceGenerator(
        ReferenceConfig(
            scaled.config.waypoints_rad,
            segment_times_s=1.01 * scaled.segment_times_s,
            max_velocity_rad_s=V_MAX,
            max_acceleration_rad_s2=A_MAX,
        )
    )
    np.testing.assert_array_equal(kept.segment_times_s, 1.01 * scaled.segment_times_s)


# -- parameters -----------------------------------------------------------------------------


def test_default_reference_file_is_the_paper_like_point_to_point_motion():
    flat = read_node_params([PAPER_PARAMS, REFERENCE_YAML], 'reference_node')
    config = ReferenceConfig.from_params(flat, origin=str(REFERENCE_YAML))
    gen = ReferenceGenerator(config)
    assert config.joint_names == tuple(f'joint{i}' for i in range(1, 7))
    assert config.interior_rule == 'min_jerk_spline'
    np.testing.assert_array_equal(config.waypoints_rad, [np.zeros(6), TARGET])
    assert (gen.start_time_s, gen.end_time_s) == (0.0, 1.5)
    q, qd, qdd = gen.sample(1.5)
    np.testing.assert_array_equal(q, TARGET)
    np.testing.assert_allclose(gen.peak_velocity_rad_s, 15 / 8 * np.abs(TARGET) / 1.5)


def _flat(**overrides) -> dict:
    flat = {
        'reference.waypoints_rad': [0.0] * 6 + TARGET.tolist(),
        'reference.segment_times_s': [1.5],
    }
    flat.update({f'reference.{k}': v for k, v in overrides.items()})
    return {k: v for k, v in flat.items() if v is not None}


def test_from_params_reads_flat_rows_limits_and_start_time():
    config = ReferenceConfig.from_params(
        _flat(
            waypoints_rad=[0.0] * 6 + TARGET.tolist() + [0.0] * 6,
            segment_times_s=None,
            max_velocity_rad_s=[2.0],
            max_acceleration_rad_s2=A_MAX.tolist(),
            start_time_s=0.5,
        )
    )
    assert config.waypoints_rad.shape == (3, 6)
    np.testing.assert_array_equal(config.max_velocity_rad_s, np.full(6, 2.0))
    assert config.start_time_s == 0.5 and config.time_scaled
    assert ReferenceGenerator(config).start_time_s == 0.5


BAD = {
    'one waypoint': (
        _flat(waypoints_rad=[0.0] * 6, segment_times_s=[]),
        r"'reference.waypoints_rad': expected at least 2 waypoints",
    ),
    'joint count': (
        _flat(waypoints_rad=[0.0] * 13),
        r"'reference.waypoints_rad': expected rows of 6 .* found 13",
    ),
    'nan waypoint': (
        _flat(waypoints_rad=[0.0] * 6 + [0.1, np.nan, 0, 0, 0, 0]),
        r"'reference.waypoints_rad'\[7\]: expected a finite value, found nan",
    ),
    'time count': (
        _flat(segment_times_s=[1.0, 1.0]),
        r"'reference.segment_times_s': expected 1 durations for 2 waypoints",
    ),
    'zero time': (
        _flat(waypoints_rad=[0.0] * 18, segment_times_s=[1.0, 0.0]),
        r"'reference.segment_times_s'\[1\]: expected a duration > 0 s, found 0.0",
    ),
    'negative time': (
        _flat(segment_times_s=[-1.5]),
        r"'reference.segment_times_s'\[0\]: expected a duration > 0",
    ),
    'nan time': (
        _flat(segment_times_s=[np.nan]),
        r"'reference.segment_times_s'\[0\]: expected a finite value",
    ),
    'no timing': (_flat(segment_times_s=None), r"'reference.segment_times_s': missing"),
    'zero limit': (
        _flat(segment_times_s=None, max_velocity_rad_s=[0.0]),
        r"'reference.max_velocity_rad_s'\[0\]: expected a limit > 0, found 0.0",
    ),
    'negative limit': (
        _flat(max_acceleration_rad_s2=[1.0] * 5 + [-2.0]),
        r"'reference.max_acceleration_rad_s2'\[5\]: expected a limit > 0",
    ),
    'limit count': (
        _flat(max_velocity_rad_s=[1.0] * 5),
        r"'reference.max_velocity_rad_s': expected 6 values",
    ),
    'times beat limits': (
        _flat(max_velocity_rad_s=[0.5]),
        r"'reference.segment_times_s': segment 0, joint1: peak velocity "
        r'0.75 rad/s exceeds reference.max_velocity_rad_s = 0.5',
    ),
    'state beyond limit': (
        _flat(
            segment_times_s=None,
            max_velocity_rad_s=[1.0],
            waypoint_velocities_rad_s=[0.0] * 11 + [1.5],
        ),
        r"'reference.waypoint_velocities_rad_s': waypoint 1, joint6: "
        r'expected \|value\| <= 1 rad/s',
    ),
    'state shape': (
        _flat(waypoint_velocities_rad_s=[0.0] * 6),
        r"'reference.waypoint_velocities_rad_s': expected shape \(2, 6\)",
    ),
    'dwell scaled': (
        _flat(waypoints_rad=[0.0] * 12, segment_times_s=None, max_velocity_rad_s=[1.0]),
        r"'reference.waypoints_rad': waypoints 0 and 1 are equal",
    ),
    'negative start': (
        _flat(start_time_s=-1.0),
        r"'reference.start_time_s': expected a finite time >= 0 s",
    ),
    'not numbers': (
        _flat(segment_times_s=['soon']),
        r"'reference.segment_times_s': expected numbers",
    ),
    'duplicate names': (
        {**_flat(), 'joint_names': ['j'] * 6},
        r"'joint_names': expected distinct names",
    ),
}


@pytest.mark.parametrize('case', BAD)
def test_bad_parameters_are_rejected_naming_the_key(case):
    flat, match = BAD[case]
    with pytest.raises(ReferenceConfigError, match=match) as info:
        ReferenceGenerator(ReferenceConfig.from_params(flat, origin='test.yaml'))
    assert isinstance(info.value, ParamsError) and isinstance(info.value, ValueError)
    assert str(info.value).startswith('test.yaml: key ')
    assert '\n' not in str(info.value)


def test_config_is_frozen_and_read_only():
    config = GENERATORS['spline'].config
    with pytest.raises(AttributeError):
        config.start_time_s = 1.0
    with pytest.raises(ValueError):
        config.waypoints_rad[0, 0] = 1.0
    with pytest.raises(ValueError):
        GENERATORS['spline'].coefficients[0, 0, 0] = 1.0


def test_tick_gaps_answer_every_tick_once_whatever_arrives():
    """The ticks a /clock consumer answers: every t_k = k T once, in order, though the
    first ticks or some in between never arrived (TickGaps)."""
    from trajectory.plans import TickGaps

    period = 1_000_000
    for arrivals in ([0, 1, 2, 3, 4, 5], [3, 4, 5], [2, 2, 3, 5], [0, 1, 1, 4, 5], [4, 5]):
        gaps = TickGaps()
        answered = [t for k in arrivals for t in gaps.arrived(k * period)]
        assert answered == [k * period for k in range(arrivals[-1] + 1)], arrivals
        assert gaps.period_ns == period
    held = TickGaps()
    assert held.arrived(7) == [] and held.arrived(7) == []  # T unknown yet: held
