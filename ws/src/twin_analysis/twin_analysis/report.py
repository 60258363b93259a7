"""The Markdown report of an experiment: the paper's Sec. 4 claims against this twin's runs.

Pure: no rclpy. Input is the dict of :func:`twin_analysis.analysis.analyze_runs` (the
metrics of the bags), the figures written, and the software versions; every number in the
report comes from the bags. A claim's verdict is mechanical and stated with its rule:

* a range claim ("0.040-0.080 rad") **holds** if every joint concerned lies in the
  paper's range, **partly** if some do, **does not hold** if none do; a claim about some
  joints ("some joints exceed 0.10 rad") holds if one joint does;
* a reduction claim ("reduced by 40-60 %") **holds** if every joint concerned is reduced
  by at least the lower bound, **partly** if the median reduction is positive, else
  **does not hold**; a run that diverged makes the claim **not hold** for that case.
"""

from importlib import metadata
import math
import platform

import numpy as np

from twin_analysis.analysis import JOINTS
from twin_analysis.metrics import METRIC_UNITS

LOST_TRACKING_RAD = 2.0  # max abs(e) beyond this: the loop does not hold the arm
PAYLOAD_JOINTS = (2, 3, 4, 5)  # the paper: "pronounced periodic fluctuations ... Joints 2-5"
ALL_JOINTS = (1, 2, 3, 4, 5, 6)
PAPER_DISTURBANCE = {
    2: (0.02, 0.04),
    3: (0.01, 0.03),
    4: (0.01, 0.03),
    1: (0.0, 0.01),
    5: (0.0, 0.01),
    6: (0.0, 0.01),
}

# (metric, claim text, paper conventional range, paper regression range, paper reduction
# [%] range, joints). None: the paper gives no number for it.
PAYLOAD_CLAIMS = (
    (
        'steady_pp_rad',
        'steady-state peak-to-peak position fluctuation (J2-J5)',
        (0.040, 0.080),
        (0.015, 0.035),
        (50.0, 65.0),
        PAYLOAD_JOINTS,
    ),
    (
        'transient_peak_error_rad',
        'transient position error peak ("some joints > 0.10 rad")',
        (0.10, math.inf),
        None,
        (40.0, 60.0),
        ALL_JOINTS,
    ),
    (
        'steady_error_amplitude_rad',
        'steady-state position error amplitude (max abs(e))',
        (0.04, 0.10),
        (0.02, 0.04),
        (50.0, 50.0),
        ALL_JOINTS,
    ),
    (
        'steady_error_half_pp_rad',
        'steady-state error oscillation (half peak-to-peak)',
        (0.04, 0.10),
        (0.02, 0.04),
        (50.0, 50.0),
        ALL_JOINTS,
    ),
    (
        'convergence_time_s',
        'error convergence time: abs(e) stays below max(10 % of its '
        'transient peak, 1 mrad) (regression "within 1-1.5 s")',
        None,
        (1.0, 1.5),
        None,
        ALL_JOINTS,
    ),
    (
        'velocity_error_peak_1s_rad_s',
        'velocity error peak in the first 1 s ("> 6 rad/s")',
        (6.0, math.inf),
        None,
        (40.0, 60.0),
        ALL_JOINTS,
    ),
    (
        'steady_velocity_error_amplitude_rad_s',
        'steady-state velocity error oscillation',
        None,
        None,
        (30.0, 50.0),
        ALL_JOINTS,
    ),
)


# Why the numbers come out as they do: the controller's and the parameter sets' documented,
# measured properties (ws/src/twin_controller/README.md, docs/paper_consistency.md). Shown
# in every report next to the measured summary; the summary itself is computed.
INTERPRETATION = (
    'The PID gains (eq. 18) come from the closed-loop design of twin_controller/design.py '
    '(`twin tune`): the two-mass plant and the controller linearised at 7 poses of the '
    'trajectory, sampled as the lockstep graph samples them (Ts, zero-order hold), with no '
    'payload and with 5 kg unknown / known to the controller; among a grid of pole patterns '
    'the one that rejects a 10 N m step on joint 2 best while every loop keeps all modes '
    'decaying at >= 1 1/s, a gain margin of 1.5 and stability with a one-period command '
    'delay. The same gains serve both controller modes (the paper: identical PID '
    'parameters; it does not print them). twin_controller/README.md has the analysis.',
    'With the printed damping D = 0.02 K each joint acts as a damper above K/D = 50 rad/s, '
    'so a link-side loop far stiffer than the old lambda = 20 triple pole is stable: the '
    'shipped one (Kp 161120 1/s^2, Kv 562 1/s, Ki 320000 1/s^3) holds the 5 kg payload in '
    'both modes, where the old gains (config/controller_triple_pole_20.yaml) lost the arm. '
    'Its errors then stay near the adaptation dead zone (1 mrad), so the regression term has '
    "little left to compensate: the paper's payload comparison measures the gains, not the "
    'compensation.',
    'A constant torque on a stable loop with integral action leaves neither a persistent '
    'oscillation nor an offset: the response is a decaying transient (peak, band re-entry), '
    "and the last-second amplitude and end offset measure what remains. The paper's "
    '"persistent periodic oscillations" after the 10 N m step cannot appear in a loop whose '
    'linearisation is stable unless something periodic drives it.',
    'The self-consistent set has the Rayleigh damping that the printed xi = 0.01 implies (D '
    'about 1000x smaller than the printed D). No link-side PID of the design grid is stable '
    'on it; its runs use the flexible-joint mode (config/controller_flexible_joint.yaml: the '
    "paper's law plus a collocated motor-side damping -B_c (thd - qd) on /motor_states), "
    'chosen by the same analysis. That mode is beyond the paper.',
)


# One line per metric of twin_analysis.metrics.joint_metrics (its docstring has the equations).
METRIC_DEFINITIONS = {
    'settling_time_s': 'first time after which abs(q − q_f) stays within 2 % of the step '
    'abs(q_f − q_0) (before any disturbance); ∞: never',
    'overshoot_percent': 'largest excursion beyond q_f in the direction of motion, % of the step',
    'steady_pp_rad': 'max q − min q in the steady window W = [t_m + 1 s, t_end] (shorter '
    'runs: the second half of [t_m, t_end])',
    'transient_peak_error_rad': 'max abs(e), e = q_d − q, over [0, t_m + 0.5 s] (and before '
    'a disturbance)',
    'steady_error_amplitude_rad': 'max abs(e) in W (includes a constant offset)',
    'steady_error_half_pp_rad': '(max e − min e) / 2 in W (the oscillation alone)',
    'velocity_error_peak_rad_s': 'max abs(ė), ė = q̇_d − q̇, over the run',
    'velocity_error_peak_1s_rad_s': 'max abs(ė) over [0, 1 s]',
    'steady_velocity_error_amplitude_rad_s': 'max abs(ė) in W',
    'convergence_time_s': 'first time after which abs(e) stays below max(10 % of the '
    'transient peak, 1 mrad); ∞: never',
    'steady_offset_rad': 'mean e in W, signed (an offset the integral has not removed)',
    'disturbance_response_rad': '(max q − min q) / 2 over [t_d, t_end]: the ± amplitude',
    'disturbance_peak_deviation_rad': 'max abs(q − q(t_d)) over [t_d, t_end]',
    'disturbance_band_reentry_s': 'time after t_d from which abs(q − q(t_d)) stays within '
    'max(10 % of the peak deviation, 1 mrad); ∞: never',
    'disturbance_last_second_amplitude_rad': '(max q − min q) / 2 over the last 1 s: what '
    'oscillation persists',
    'disturbance_end_offset_rad': 'mean e over the last 0.1 s, signed: the offset left',
}


def software_versions() -> dict[str, str]:
    """Versions of the software that computed the runs."""
    versions = {'python': platform.python_version()}
    for label, dist in (
        ('pinocchio', 'pin'),
        ('rclpy', 'ros-jazzy-rclpy'),
        ('numpy', 'numpy'),
        ('rosbags', 'rosbags'),
        ('matplotlib', 'matplotlib'),
    ):
        try:
            versions[label] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[label] = 'not installed'
    return versions


def _values(summary: dict, metric: str, joints) -> np.ndarray:
    out = []
    for j in joints:
        v = summary['metrics'][metric][JOINTS[j - 1]]
        out.append(math.nan if v is None else float(v))
    return np.asarray(out)


def _num(v: float, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return '–'
    if isinstance(v, str):
        return '∞' if v == 'inf' else v
    if math.isinf(v):
        return '∞'
    if v == 0:
        return '0'
    if abs(v) >= 1e4 or abs(v) < 1e-3:
        return f'{v:.{digits - 1}e}'
    return f'{v:.{digits}g}'


def _span(values: np.ndarray) -> str:
    finite = values[~np.isnan(values)]
    if finite.size == 0:
        return '–'
    lo, hi = float(np.min(finite)), float(np.max(finite))
    return _num(lo) if lo == hi else f'{_num(lo)} … {_num(hi)}'


def _paper(rng) -> str:
    if rng is None:
        return '–'
    lo, hi = rng
    if math.isinf(hi):
        return f'> {_num(lo)}'
    return f'≈ {_num(lo)}' if lo == hi else f'{_num(lo)} – {_num(hi)}'


def _range_verdict(values: np.ndarray, rng) -> str:
    if rng is None:
        return ''
    finite = values[~np.isnan(values)]
    if finite.size == 0:
        return 'not measurable'
    lo, hi = rng
    inside = (finite >= lo) & (finite <= hi)
    if math.isinf(hi):  # "some joints exceed lo": one joint is enough
        return (
            f'holds ({int(inside.sum())}/{finite.size} joints above)'
            if np.any(inside)
            else 'does not hold (all below)'
        )
    if np.all(inside):
        return 'holds'
    if np.any(inside):
        return f'partly ({int(inside.sum())}/{finite.size} joints)'
    side = 'above' if np.all(finite > hi) else 'below' if np.all(finite < lo) else 'outside'
    return f'does not hold (all {side})'


def _reduction_verdict(reductions: np.ndarray, rng) -> str:
    if rng is None:
        return ''
    finite = reductions[~np.isnan(reductions)]
    if finite.size == 0:
        return 'not measurable'
    if np.all(finite >= rng[0]):
        return "holds (beyond the paper's range)" if np.min(finite) > rng[1] else 'holds'
    if np.median(finite) > 0:
        return f'partly ({int((finite >= rng[0]).sum())}/{finite.size} joints ≥ {rng[0]:g} %)'
    return 'does not hold (regression not better)'


def _status(summary: dict | None) -> str:
    if summary is None:
        return 'not run'
    if summary.get('status') == 'diverged':
        return f'**diverged at t = {summary["diverged_at_s"]:.3f} s**'
    return str(summary.get('status', 'unknown'))


def _run(analysis: dict, pset: str, scenario: str, mode: str) -> dict | None:
    name = analysis['results'].get(pset, {}).get(scenario, {}).get(mode)
    return analysis['runs'][name] if name else None


def _reduction(analysis, pset, scenario, metric, joints) -> np.ndarray:
    red = analysis['reductions'].get(pset, {}).get(scenario, {}).get(metric)
    if red is None:
        return np.full(len(joints), math.nan)
    return np.asarray(
        [math.nan if red[JOINTS[j - 1]] is None else red[JOINTS[j - 1]] for j in joints],
        dtype=float,
    )


def no_load_section(analysis: dict, pset: str) -> list[str]:
    conv, reg = (_run(analysis, pset, 'no_load', m) for m in ('conventional', 'regression'))
    if conv is None and reg is None:
        return []
    lines = [
        '| claim (paper, no load) | paper | conventional | regression | verdict |',
        '|---|---|---|---|---|',
    ]
    rows = []
    for summary in (conv, reg):
        if summary is None or summary.get('status') == 'diverged':
            rows.append(None)
            continue
        rows.append(
            {
                'settle': _values(summary, 'settling_time_s', ALL_JOINTS),
                'over': _values(summary, 'overshoot_percent', ALL_JOINTS),
                'pp': _values(summary, 'steady_pp_rad', ALL_JOINTS),
                'peak': _values(summary, 'transient_peak_error_rad', ALL_JOINTS),
            }
        )

    def cell(i, key, summary):
        return _status(summary) if rows[i] is None else _span(rows[i][key])

    ok_settle = all(r is not None and np.all(r['settle'] <= 2.0) for r in rows)
    ok_over = all(r is not None and np.all(r['over'] < 1.0) for r in rows)
    ok_osc = all(r is not None and np.all(r['pp'] < 1e-3) for r in rows)
    lines.append(
        f'| settle to the target (2 % band), all joints [s] | within 1.5 – 2 | '
        f'{cell(0, "settle", conv)} | {cell(1, "settle", reg)} | '
        f'{"holds" if ok_settle else "does not hold"} |'
    )
    lines.append(
        f'| no noticeable overshoot [% of the step] | ≈ 0 (read: < 1 %) | '
        f'{cell(0, "over", conv)} | {cell(1, "over", reg)} | '
        f'{"holds" if ok_over else "does not hold"} |'
    )
    lines.append(
        f'| no oscillation: steady p-p [rad] | ≈ 0 (read: < 1e-3 rad) | '
        f'{cell(0, "pp", conv)} | {cell(1, "pp", reg)} | '
        f'{"holds" if ok_osc else "does not hold"} |'
    )
    if rows[0] is not None and rows[1] is not None:
        diff = float(np.max(np.abs(rows[0]['peak'] - rows[1]['peak'])))
        lines.append(
            f'| the two models differ negligibly: max abs difference of the error '
            f'peaks [rad] | negligible | {_num(diff)} | | '
            f'{"holds" if diff < 1e-3 else "does not hold"} |'
        )
    return lines


def payload_section(analysis: dict, pset: str, scenario: str) -> list[str]:
    conv, reg = (_run(analysis, pset, scenario, m) for m in ('conventional', 'regression'))
    if conv is None and reg is None:
        return []
    lines = [
        f'Runs: conventional {_status(conv)}, regression {_status(reg)}.',
        '',
        '| claim (paper, payload) | unit | paper conv. | twin conv. | verdict | '
        'paper reg. | twin reg. | verdict | paper reduction | twin reduction [%] | '
        'verdict |',
        '|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    diverged = [s for s in (conv, reg) if s is not None and s.get('status') == 'diverged']
    for metric, text, p_conv, p_reg, p_red, joints in PAYLOAD_CLAIMS:
        cells = []
        for summary, rng in ((conv, p_conv), (reg, p_reg)):
            if summary is None:
                cells += ['not run', '']
                continue
            values = _values(summary, metric, joints)
            verdict = _range_verdict(values, rng)
            if summary.get('status') == 'diverged' and rng is not None:
                verdict = 'does not hold (diverged)'
            cells += [_span(values), verdict]
        red = _reduction(analysis, pset, scenario, metric, joints)
        red_verdict = _reduction_verdict(red, p_red)
        if diverged and p_red is not None:
            red_verdict = 'does not hold (a run diverged)'
        lines.append(
            f'| {text} | {METRIC_UNITS[metric]} | {_paper(p_conv)} | {cells[0]} | '
            f'{cells[1]} | {_paper(p_reg)} | {cells[2]} | {cells[3]} | '
            f'{_paper(p_red)} | {_span(red)} | {red_verdict} |'
        )
    return lines


def disturbance_section(analysis: dict, pset: str, scenario: str = 'disturbance') -> list[str]:
    """Peak / band re-entry / last-second oscillation / end offset per joint and mode, next
    to the paper's ± amplitudes."""
    lines = []
    for mode in ('conventional', 'regression'):
        summary = _run(analysis, pset, scenario, mode)
        if summary is None:
            continue
        baseline = analysis['disturbance_baseline'].get(pset, {}).get(mode)
        max_q = [summary['max_abs_q_rad'][j] for j in JOINTS]
        bounded = summary.get('status') != 'diverged' and all(
            v is not None and v < 10.0 for v in max_q
        )
        m = summary['metrics']
        lines += [
            f'**{mode}** ({_status(summary)}; bounded: '
            f'{"yes" if bounded else "NO"}, max abs(q) = {_span(np.asarray(max_q))} rad)',
            '',
            '| joint | paper ± amplitude [rad] | peak deviation from q(t_d) [rad] | '
            'band re-entry [s] | last-second ± amplitude [rad] | end offset e [rad] | '
            'without disturbance, ± over the same window [rad] | verdict (peak vs '
            'paper) |',
            '|---|---|---|---|---|---|---|---|',
        ]
        for j in ALL_JOINTS:
            lo, hi = PAPER_DISTURBANCE[j]
            paper = f'< {hi:g}' if lo == 0 else f'{lo:g} – {hi:g}'
            name = JOINTS[j - 1]
            base = baseline[name] if baseline else None
            peak = m['disturbance_peak_deviation_rad'][name]
            cells = [
                _num(m[k][name])
                for k in (
                    'disturbance_peak_deviation_rad',
                    'disturbance_band_reentry_s',
                    'disturbance_last_second_amplitude_rad',
                    'disturbance_end_offset_rad',
                )
            ]
            verdict = _range_verdict(np.asarray([math.nan if peak is None else peak]), (lo, hi))
            lines.append(f'| {j} | ± {paper} | {" | ".join(cells)} | ± {_num(base)} | {verdict} |')
        lines.append('')
    return lines


NO_OSCILLATION_RAD = 0.005  # steady p-p below this (8x under the paper's 0.040): none to cut
PERSISTENT_FRACTION = 0.5  # last-second amplitude >= this x the peak: the oscillation persists


def _strict_reduction(reductions: np.ndarray, lower: float) -> str:
    finite = reductions[~np.isnan(reductions)]
    if finite.size == 0:
        return 'not measurable'
    return 'holds' if np.all(finite >= lower) else 'does not hold'


def _verdict_row(claim: str, paper: str, measured: str, verdict: str, why: str) -> str:
    return f'| {claim} | {paper} | {measured} | **{verdict}** | {why} |'


def claims_section(analysis: dict, pset: str) -> list[str]:
    """The paper's claims one by one: holds / does not hold / cannot hold, and why."""
    rows = []
    conv_nl, reg_nl = (_run(analysis, pset, 'no_load', m) for m in ('conventional', 'regression'))
    ok = [s for s in (conv_nl, reg_nl) if s is not None and s.get('status') != 'diverged']
    if len(ok) == 2:
        settle = np.concatenate([_values(s, 'settling_time_s', ALL_JOINTS) for s in ok])
        over = np.concatenate([_values(s, 'overshoot_percent', ALL_JOINTS) for s in ok])
        peaks = [_values(s, 'transient_peak_error_rad', ALL_JOINTS) for s in ok]
        diff = float(np.max(np.abs(peaks[0] - peaks[1])))
        rows.append(
            _verdict_row(
                'no load: settles within 1.5–2 s',
                '1.5 – 2 s',
                f'{_span(settle)} s',
                'holds' if np.nanmax(settle) <= 2.0 else 'does not hold',
                'the loop follows the 1.5 s quintic',
            )
        )
        rows.append(
            _verdict_row(
                'no load: no obvious overshoot',
                '≈ 0',
                f'{_span(over)} %',
                'holds' if np.nanmax(over) < 1.0 else 'does not hold',
                '',
            )
        )
        rows.append(
            _verdict_row(
                'no load: both models alike',
                'negligible difference',
                f'error peaks differ by {_num(diff)} rad',
                'holds' if diff < 1e-3 else 'does not hold',
                'no load: the error stays in the dead zone, no adaptation',
            )
        )
    conv, reg = (_run(analysis, pset, 'payload', m) for m in ('conventional', 'regression'))
    if conv is not None and reg is not None:
        diverged = [s for s in (conv, reg) if s.get('status') == 'diverged']
        pp_c = _values(conv, 'steady_pp_rad', PAYLOAD_JOINTS)
        pp_r = _values(reg, 'steady_pp_rad', PAYLOAD_JOINTS)
        amp_c = _values(conv, 'steady_error_amplitude_rad', ALL_JOINTS)
        amp_r = _values(reg, 'steady_error_amplitude_rad', ALL_JOINTS)
        if diverged:
            why = 'a run diverged: ' + ', '.join(s.get('controller', '?') for s in diverged)
            rows.append(
                _verdict_row("payload: the paper's comparison", '', '', 'does not hold', why)
            )
        else:
            still = float(np.nanmax(pp_c)) < NO_OSCILLATION_RAD
            rows.append(
                _verdict_row(
                    'payload, conventional: pronounced periodic fluctuations, steady p-p (J2–J5)',
                    '0.040 – 0.080 rad',
                    f'{_span(pp_c)} rad',
                    _range_verdict(pp_c, (0.040, 0.080)).split(' (')[0],
                    'the designed loop holds the unknown 5 kg without a steady oscillation '
                    '(linearised: every mode decays; `twin stability`)'
                    if still
                    else 'outside the range (see the payload table below)',
                )
            )
            rows.append(
                _verdict_row(
                    'payload, regression: steady p-p (J2–J5)',
                    '0.015 – 0.035 rad',
                    f'{_span(pp_r)} rad',
                    _range_verdict(pp_r, (0.015, 0.035)).split(' (')[0],
                    '',
                )
            )
            red = _reduction(analysis, pset, 'payload', 'steady_pp_rad', PAYLOAD_JOINTS)
            rows.append(
                _verdict_row(
                    'payload: regression cuts the steady p-p by 50–65 %',
                    '50 – 65 %',
                    f'{_span(red)} %',
                    'cannot hold' if still else _strict_reduction(red, 50.0),
                    f'there is no steady oscillation to reduce (conventional p-p < '
                    f'{NO_OSCILLATION_RAD:g} rad); the errors stay within a few 1 mrad dead '
                    'zones, so the regression term hardly adapts'
                    if still
                    else '',
                )
            )
            rows.append(
                _verdict_row(
                    'payload: steady error amplitude conv. → reg.',
                    '0.04 – 0.10 → 0.02 – 0.04 rad',
                    f'{_span(amp_c)} → {_span(amp_r)} rad',
                    'does not hold'
                    if np.nanmax(amp_c) < 0.04
                    else _range_verdict(amp_c, (0.04, 0.10)).split(' (')[0],
                    "the stiffer loop keeps both far below the paper's"
                    if np.nanmax(amp_c) < 0.04
                    else '',
                )
            )
            red = _reduction(analysis, pset, 'payload', 'transient_peak_error_rad', ALL_JOINTS)
            rows.append(
                _verdict_row(
                    'payload: transient error peaks cut by 40–60 %',
                    '40 – 60 %',
                    f'{_span(red)} %',
                    _strict_reduction(red, 40.0),
                    'the regression term adapts only where abs(e) > 1 mrad'
                    if np.nanmax(np.abs(red)) < 10.0
                    else '',
                )
            )
    for mode in ('conventional', 'regression'):
        dist = _run(analysis, pset, 'disturbance', mode)
        if dist is None:
            continue
        if dist.get('status') == 'diverged':
            rows.append(
                _verdict_row(
                    f'disturbance ({mode}): bounded, no divergence',
                    '',
                    _status(dist),
                    'does not hold',
                    '',
                )
            )
            continue
        peak = _values(dist, 'disturbance_peak_deviation_rad', ALL_JOINTS)
        last = _values(dist, 'disturbance_last_second_amplitude_rad', ALL_JOINTS)
        end = np.abs(_values(dist, 'disturbance_end_offset_rad', ALL_JOINTS))
        rows.append(
            _verdict_row(
                f'disturbance ({mode}): J2 ± 0.02–0.04 rad',
                '0.02 – 0.04 rad',
                f'peak {_num(peak[1])} rad',
                _range_verdict(peak[1:2], (0.02, 0.04)).split(' (')[0],
                'read as the peak excursion from q(t_d)',
            )
        )
        rows.append(
            _verdict_row(
                f'disturbance ({mode}): J3, J4 ± 0.01–0.03 rad',
                '0.01 – 0.03 rad',
                f'peaks {_num(peak[2])}, {_num(peak[3])} rad (J3/J2 = {_num(peak[2] / peak[1])})',
                _range_verdict(peak[2:4], (0.01, 0.03)).split(' (')[0],
                'the J3/J2 ratio is set by the coupling of M(q) for the assumed axes (J2–J4 '
                'parallel pitch, Figure 1 unavailable), not by the gains',
            )
        )
        others = peak[[0, 4, 5]]
        rows.append(
            _verdict_row(
                f'disturbance ({mode}): J1, J5, J6 below ± 0.01 rad',
                '< 0.01 rad',
                f'peaks {_span(others)} rad',
                _range_verdict(others, (0.0, 0.01)).split(' (')[0],
                '',
            )
        )
        t_d, t_end = dist.get('disturbance_start_s'), dist.get('sim_end_s')
        if t_d is None or t_end - 1.0 < t_d + 1.0:
            verdict, why = 'not measurable', 'the run ends less than 2 s after t_d'
        else:
            ratio = float(last[1] / peak[1]) if peak[1] else math.nan
            persists = ratio >= PERSISTENT_FRACTION
            verdict = 'holds' if persists else 'cannot hold'
            why = (
                ''
                if persists
                else (
                    f'the J2 response decays (last-second amplitude {_num(100 * ratio)} % of the '
                    'peak): a constant torque on a stable loop with integral action leaves '
                    'neither an oscillation nor an offset'
                )
            )
        rows.append(
            _verdict_row(
                f'disturbance ({mode}): persistent periodic oscillation of J2 (J3, J4)',
                'persistent, ± 0.02 – 0.04 rad',
                f'last-second ± {_span(last[1:4])} rad, end offset {_span(end[1:4])} rad',
                verdict,
                why,
            )
        )
        max_q = np.asarray([dist['max_abs_q_rad'][j] for j in JOINTS], dtype=float)
        rows.append(
            _verdict_row(
                f'disturbance ({mode}): bounded, no divergence',
                'bounded',
                f'max abs(q) {_span(max_q)} rad',
                'holds',
                '',
            )
        )
    if not rows:
        return []
    return [
        '| claim (paper Sec. 4) | paper | this twin | verdict | why |',
        '|---|---|---|---|---|',
        *rows,
        '',
    ]


def runs_table(analysis: dict, bag_root: str | None = None) -> list[str]:
    lines = [
        '| run | status | sim end [s] | ticks | wall [s] | loop real-time factor | bag |',
        '|---|---|---|---|---|---|---|',
    ]
    for name, s in analysis['runs'].items():
        rtf = s.get('real_time_factor')
        wall = s.get('total_wall_s')
        lines.append(
            f'| {name} | {_status(s)} | {s["sim_end_s"]:.3f} | {s["ticks"]} | '
            f'{_num(wall) if wall is not None else "–"} | '
            f'{_num(rtf) if rtf is not None else "–"} | `{s["bag"]}` |'
        )
    return lines


def metric_tables(analysis: dict) -> list[str]:
    """Every metric per joint for every run (the appendix)."""
    lines = []
    for name, s in analysis['runs'].items():
        lines += [
            f'#### {name} ({_status(s)})',
            '',
            '| metric | unit | ' + ' | '.join(f'J{i}' for i in ALL_JOINTS) + ' |',
            '|---|---|' + '---|' * 6,
        ]
        for metric, per in s['metrics'].items():
            lines.append(
                f'| {metric} | {METRIC_UNITS.get(metric, "")} | '
                + ' | '.join(
                    _num(per[j] if not isinstance(per[j], str) else per[j]) for j in JOINTS
                )
                + ' |'
            )
        lines.append('')
    return lines


def settings_section(analysis: dict) -> list[str]:
    runs = list(analysis['runs'].values())
    with_settings = [r for r in runs if 'control_period_s' in r]
    if not with_settings:
        return ['* (no run.json: settings unknown)'] if runs else []
    ts = {x['control_period_s'] for x in with_settings}
    sub = {x['plant_substeps'] for x in with_settings}
    lines = [
        f'* Control period / plant period Ts: {", ".join(f"{v * 1e3:g} ms" for v in ts)}'
        f'; plant sub-steps per period: {", ".join(str(v) for v in sub)} '
        f'(RK4 step Ts / sub-steps).',
        '* Payload masses [kg] per scenario: '
        + ', '.join(sorted({f'{x["scenario"]} {x["payload_mass_kg"]:g}' for x in with_settings})),
        '* Controller parameters, identical for both modes (except `controller.mode`) and '
        'for every scenario of a parameter set (a scenario may say that the controller '
        'knows the payload, `controller.payload_mass_kg`):',
        '',
    ]
    sets = sorted({r.get('parameter_set') for r in with_settings}, key=str)
    first = {p: next(r for r in with_settings if r.get('parameter_set') == p) for p in sets}
    keys = sorted(
        {k for r in first.values() for k in r['controller_params']}
        - {'controller.mode', 'controller.payload_mass_kg'}
    )
    lines += [
        '| parameter | ' + ' | '.join(f'`{p}`' for p in sets) + ' |',
        '|---|' + '---|' * len(sets),
    ]
    for key in keys:
        lines.append(
            f'| `{key}` | '
            + ' | '.join(f'`{first[p]["controller_params"].get(key, "–")}`' for p in sets)
            + ' |'
        )
    lines.append('')
    return lines


def _figure_lines(figures, out_dir, group: str) -> list[str]:
    lines = []
    for g, title, path in figures:
        if g == group:
            rel = path.relative_to(out_dir) if path.is_relative_to(out_dir) else path
            lines += [f'![{title}]({rel.as_posix()})', '']
    return lines


def build_report(
    analysis: dict,
    figures: list,
    out_dir,
    *,
    versions: dict,
    command: str,
    wall_s: float | None = None,
    notes: list[str] = (),
) -> str:
    """The report as Markdown; figure links are relative to ``out_dir``."""
    from pathlib import Path

    out_dir = Path(out_dir)
    sets = list(analysis['results'])
    lines = [
        '# Experiment report: Wen et al. 2026, Sec. 4, on the ROS 2 twin',
        '',
        f'Produced by `{command}`'
        + (f' in {wall_s:.0f} s wall time' if wall_s else '')
        + '. Every number below is computed from the recorded bags alone '
        '(`twin analyze`); `metrics.json` holds every metric per run and joint '
        '(null: not defined; "inf": never reached within the run).',
        '',
    ]
    lines += ['## Summary (measured)', ''] + headlines(analysis) + ['']
    if notes:
        lines += ['### Runs that did not complete or were repeated', '']
        lines += [f'* {n}' for n in notes] + ['']
    claim_rules = (
        "Verdicts: **holds** when every joint concerned lies in the paper's range "
        '(a reduction: every joint reduced by at least the lower bound), **does not '
        'hold** when measurable but outside, **partly** when some joints are, '
        '**cannot hold** when the claim needs a phenomenon the loop does not have: '
        f'a steady oscillation (conventional p-p >= {NO_OSCILLATION_RAD:g} rad) to '
        'reduce, or a disturbance response that still has half its peak amplitude '
        'in the last second of the run.'
    )
    for i, pset in enumerate(sets):
        claims = claims_section(analysis, pset)
        if claims:
            lines += [f"### The paper's claims, one by one: `{pset}`", '']
            lines += ([claim_rules, ''] if i == 0 else []) + claims
    lines += ['### Why (design notes of the controller and the parameter sets)', '']
    lines += [f'* {n}' for n in INTERPRETATION] + ['']
    lines += [
        '## What ran',
        '',
        'Each run is the lockstep node graph (plant, reference, controller, recorder as '
        'separate processes over DDS), recorded to a bag. Both controller modes use '
        'identical gains (as in the paper); the self-consistent set runs in the '
        'flexible-joint mode (beyond the paper).',
        '',
    ]
    lines += settings_section(analysis)
    lines += ['Software: ' + ', '.join(f'{k} {v}' for k, v in versions.items()) + '.', '']
    lines += ['### Runs', ''] + runs_table(analysis) + ['']
    bags = ' '.join(f'`{s["bag"]}`' for s in analysis['runs'].values())
    lines += [
        'Re-analyse these bags (metrics, figures, report) with:',
        '',
        '```',
        'scripts/twin analyze '
        + ' '.join(s['bag'] for s in analysis['runs'].values())
        + ' --out ANALYSIS_DIR',
        '```',
        '',
    ]
    del bags
    lines += [
        '## Claims of the paper against this twin',
        '',
        'Verdict rules: a range claim holds if every joint concerned lies in the '
        "paper's range (partly: some do; a claim about 'some joints' holds if one "
        'does); a reduction claim holds if every joint is '
        'reduced by at least the lower bound (partly: the median reduction is '
        'positive); a diverged run fails every claim of its case. Reductions are '
        '100 (conventional − regression) / conventional.',
        '',
    ]
    for pset in sets:
        scen = analysis['results'][pset]
        lines += [f'### Parameter set `{pset}`', '']
        if 'no_load' in scen:
            lines += ['#### No load (paper Fig. 7)', ''] + no_load_section(analysis, pset)
            lines += [''] + _figure_lines(figures, out_dir, f'{pset}-no_load')
        for scenario in scen:
            if not scenario.startswith('payload'):
                continue
            mass = next(
                (
                    s.get('payload_mass_kg')
                    for s in analysis['runs'].values()
                    if s.get('scenario') == scenario and s.get('parameter_set') == pset
                ),
                None,
            )
            lines += [
                f'#### Payload `{scenario}`'
                + (f', {mass:g} kg at the tool' if mass is not None else '')
                + ' (paper Figs. 8-10)',
                '',
            ]
            lines += payload_section(analysis, pset, scenario) + ['']
            lines += _figure_lines(figures, out_dir, f'{pset}-{scenario}')
        for scenario in scen:
            if not scenario.startswith('disturbance'):
                continue
            title = (
                'Disturbance (paper Fig. 11)'
                if scenario == 'disturbance'
                else f'Disturbance variant `{scenario}`'
            )
            lines += [f'#### {title}', ''] + disturbance_section(analysis, pset, scenario)
            lines += _figure_lines(figures, out_dir, f'{pset}-{scenario}')
        for scenario in scen:
            if scenario != 'no_load' and not scenario.startswith(('payload', 'disturbance')):
                lines += [f'#### `{scenario}`', ''] + _figure_lines(
                    figures, out_dir, f'{pset}-{scenario}'
                )
    others = sorted({g for g, _t, _p in figures if not any(g.startswith(f'{p}-') for p in sets)})
    for group in others:
        lines += [f'### Bag `{group}`', ''] + _figure_lines(figures, out_dir, group)
    lines += [
        '## Appendix: every metric per run and joint',
        '',
        'Metrics (per joint; t_m: motion end, from /reference; t_d: disturbance start, '
        'from /disturbance):',
        '',
        '| metric | unit | definition |',
        '|---|---|---|',
    ]
    lines += [f'| `{k}` | {METRIC_UNITS[k]} | {v} |' for k, v in METRIC_DEFINITIONS.items()]
    lines += [''] + metric_tables(analysis)
    return '\n'.join(lines) + '\n'


def _max_error(summary: dict) -> str:
    return _span(
        np.asarray(
            [v if v is not None else math.nan for v in summary['max_abs_error_rad'].values()],
            dtype=float,
        )
    )


def headlines(analysis: dict) -> list[str]:
    """Plain sentences per parameter set and scenario, from the metrics (the summary)."""
    lines = []
    for pset, scenarios in analysis['results'].items():
        for scenario in scenarios:
            conv, reg = (_run(analysis, pset, scenario, m) for m in ('conventional', 'regression'))
            states = []
            for mode, name in scenarios[scenario].items():
                s = analysis['runs'][name]
                if s.get('status') == 'diverged':
                    states.append(
                        f'{mode} **diverged at t = {s["diverged_at_s"]:.3f} s** '
                        f'(max abs(e) per joint before it: {_max_error(s)} rad)'
                    )
                elif s.get('status') not in ('complete', 'unknown'):
                    states.append(
                        f'{mode} run {s.get("status")} ({s.get("message", "")}; '
                        f'the bag holds {s["ticks"]} ticks, max abs(e) per joint '
                        f'{_max_error(s)} rad)'
                    )
                elif max((v or 0.0) for v in s['max_abs_error_rad'].values()) > LOST_TRACKING_RAD:
                    states.append(
                        f"{mode} did not trip the plant's divergence bound but "
                        f'lost the arm: max abs(e) per joint {_max_error(s)} rad'
                    )
                else:
                    states.append(
                        f'{mode} stayed bounded (max abs(e) per joint {_max_error(s)} rad)'
                    )
            text = f'`{pset}` / `{scenario}`: ' + '; '.join(states) + '.'
            both = (
                conv is not None
                and reg is not None
                and not any(s.get('status') == 'diverged' for s in (conv, reg))
            )
            if both and scenario.startswith('payload'):
                parts = []
                for metric, label in (
                    ('steady_pp_rad', 'steady p-p'),
                    ('transient_peak_error_rad', 'transient error peak'),
                    ('steady_error_amplitude_rad', 'steady error amplitude'),
                    ('velocity_error_peak_1s_rad_s', 'velocity error peak (first 1 s)'),
                ):
                    joints = PAYLOAD_JOINTS if metric == 'steady_pp_rad' else ALL_JOINTS
                    red = _reduction(analysis, pset, scenario, metric, joints)
                    finite = red[~np.isnan(red)]
                    if finite.size:
                        better = int(np.sum(finite > 0))
                        parts.append(
                            f'{label} reduced by {_span(red)} % (median '
                            f'{np.median(finite):.0f} %; regression better in '
                            f'{better}/{finite.size} joints)'
                        )
                text += ' Regression vs conventional: ' + '; '.join(parts) + '.'
            if (
                scenario.startswith('payload')
                and conv is not None
                and reg is not None
                and not both
            ):
                if reg.get('status') == 'diverged' and conv.get('status') != 'diverged':
                    worst = max((v or 0.0) for v in conv['max_abs_error_rad'].values())
                    text += (
                        ' **Regression does not beat conventional here**: it diverges, '
                        "while the conventional run stays below the plant's divergence "
                        'bound'
                        + (
                            f' but does not hold the arm either (max abs(e) {_num(worst)} rad)'
                            if worst > LOST_TRACKING_RAD
                            else ''
                        )
                        + '; see the design notes below for why.'
                    )
                else:
                    text += ' No comparison: both runs diverged.'
            if both and scenario == 'no_load':
                c = _values(conv, 'settling_time_s', ALL_JOINTS)
                o = _values(conv, 'overshoot_percent', ALL_JOINTS)
                text += (
                    f' 2 % settling {_span(c)} s, overshoot ≤ {_num(float(np.nanmax(o)))} %'
                    ' of the step.'
                )
            if both and scenario.startswith('disturbance'):
                for mode, s in (('conventional', conv), ('regression', reg)):
                    v = _values(s, 'disturbance_peak_deviation_rad', ALL_JOINTS)
                    last = _values(s, 'disturbance_last_second_amplitude_rad', ALL_JOINTS)
                    text += (
                        f' {mode}: peak deviation J2 {_num(v[1])} rad (paper ± 0.02 – '
                        f'0.04), J3/J4 {_num(v[2])}/{_num(v[3])} (paper ± 0.01 – 0.03), '
                        f'J1/J5/J6 {_num(v[0])}/{_num(v[4])}/{_num(v[5])} (paper < ± '
                        f'0.01); last-second ± amplitude {_span(last)} rad.'
                    )
            lines.append(f'* {text}')
    return lines
