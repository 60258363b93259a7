"""``twin stability`` and ``twin tune``: the closed-loop analysis of the shipped controller and
the gain design (twin_controller.analysis, twin_controller.design)."""

import argparse
import json
import math
from pathlib import Path
import sys


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.replace(',', ' ').split())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'expected comma-separated numbers, found {text!r}'
        ) from None


def _names(text: str) -> list[str]:
    return [n for n in text.replace(',', ' ').split() if n]


def add_parser(subparsers) -> None:
    stability = subparsers.add_parser(
        'stability',
        help='closed-loop eigenvalues, margin and disturbance peaks of the '
        'controller files at poses of the trajectory (exit 1 if a loop is unstable)',
    )
    stability.add_argument(
        '--params',
        default=None,
        help='parameter set or structural params '
        'file (default paper_as_printed); a shipped set brings its '
        'controller mode',
    )
    stability.add_argument(
        '--param-file',
        dest='extra',
        action='append',
        type=Path,
        default=[],
        help='an extra params file applied last (repeatable), e.g. another controller file',
    )
    stability.add_argument(
        '--poses',
        type=int,
        default=7,
        metavar='N',
        help='poses sampled along the reference (default 7)',
    )
    stability.add_argument('--joint', type=int, default=2, help='disturbed joint (default 2)')
    stability.add_argument(
        '--torque',
        type=float,
        default=10.0,
        metavar='NM',
        help='disturbance step [N m] (default 10)',
    )
    stability.add_argument(
        '--delay-ticks',
        type=int,
        choices=(0, 1),
        default=0,
        help='extra command delay (0: the lockstep graph)',
    )
    stability.add_argument(
        '--out',
        type=Path,
        default=None,
        metavar='DIR',
        help='write the pole map and step-response figures here',
    )
    stability.add_argument('--json', type=Path, default=None, metavar='FILE')
    stability.set_defaults(func=_stability)

    tune = subparsers.add_parser(
        'tune',
        help='design PID gains (and the flexible-joint term) from the closed-loop '
        'analysis: best disturbance rejection subject to margins',
    )
    tune.add_argument(
        '--params',
        type=_names,
        default=['paper_as_printed'],
        metavar='LIST',
        help='parameter sets the gains must hold (default paper_as_printed)',
    )
    tune.add_argument(
        '--lambdas',
        type=_floats,
        default=None,
        metavar='LIST',
        help='PD bandwidths lambda [rad/s] to search',
    )
    tune.add_argument('--zetas', type=_floats, default=None, metavar='LIST')
    tune.add_argument(
        '--integral-rates',
        type=_floats,
        default=None,
        metavar='LIST',
        help='integral poles lambda_i [1/s]',
    )
    tune.add_argument(
        '--motor-damping-rates',
        type=_floats,
        default=(0.0,),
        metavar='LIST',
        help="beta [1/s] of B_c = beta J (default 0: the paper's law)",
    )
    tune.add_argument('--gain-margin', type=float, default=1.5)
    tune.add_argument(
        '--min-decay',
        type=float,
        default=1.0,
        metavar='PER_S',
        help='every mode decays at least this fast [1/s] (default 1)',
    )
    tune.add_argument(
        '--no-delay-robust',
        dest='delay_robust',
        action='store_false',
        help='do not require stability with a one-period command delay',
    )
    tune.add_argument('--torque-limit', type=float, default=25.0, metavar='NM')
    tune.add_argument('--poses', type=int, default=7, metavar='N')
    tune.add_argument(
        '--write',
        type=Path,
        default=None,
        metavar='FILE',
        help='write the best gains as a controller params file (overrides)',
    )
    tune.add_argument(
        '--out',
        type=Path,
        default=None,
        metavar='DIR',
        help='write the margin-over-lambda figure and every candidate (JSON)',
    )
    tune.set_defaults(func=_tune)


def _poses(files, n: int):
    import numpy as np
    from trajectory.reference import ReferenceConfig, ReferenceGenerator
    from twin_common.params_file import read_node_params

    if n < 2:
        raise ValueError(f'--poses: expected >= 2, found {n}')
    reference = ReferenceGenerator(
        ReferenceConfig.from_params(
            read_node_params(files, 'reference_node'), ', '.join(str(f) for f in files)
        )
    )
    return reference.sample(np.linspace(reference.start_time_s, reference.end_time_s, n))[0]


def _config(files):
    from twin_common.params_file import read_node_params
    from twin_controller.computed_torque import ControllerConfig
    from twin_description.structure import StructuralParams

    origin = ', '.join(str(f) for f in files)
    flat = read_node_params(files, 'controller_node')
    structure = StructuralParams.from_params(flat, origin)
    return structure, ControllerConfig.from_params(flat, structure, origin)


def _stability(args) -> int:
    import numpy as np
    from twin_bringup.scenarios import param_files
    from twin_controller.analysis import PAPER_CASES, LoopGains, linearise

    if not 1 <= args.joint <= 6:
        raise ValueError(f'--joint: expected 1..6, found {args.joint}')
    files = param_files(args.params, 'no_load', args.extra)
    structure, config = _config(files)
    gains = LoopGains.from_config(config)
    poses = _poses(files, args.poses)
    ts = config.control_period_s
    print(
        f'parameter set {structure.parameter_set}; Kp {config.kp[0]:g} 1/s^2, Kv '
        f'{config.kv[0]:g} 1/s, Ki {config.ki[0]:g} 1/s^3 (joint 1), B_c '
        f'{np.round(config.motor_damping_nms_per_rad, 6).tolist()} N m s/rad; Ts {ts:g} s, '
        f'delay {args.delay_ticks} tick(s); {args.torque:g} N m step on joint {args.joint}'
    )
    print(
        f'{"pose":>4} {"case":<13} {"max |z|":>9} {"decay 1/s":>9} {"least zeta":>10} '
        f'{"at rad/s":>9}  peak |e| per joint [rad]'
    )
    rows, worst = [], 0.0
    final = {}
    for i, q0 in enumerate(poses):
        for case in PAPER_CASES:
            loop = linearise(
                structure,
                q0,
                gains,
                ts,
                payload=case.payload,
                payload_known=case.payload_known,
                delay_ticks=args.delay_ticks,
            )
            report = loop.report(args.joint, args.torque, 1.5)
            zeta = report.damping_ratio
            k = int(np.argmin(np.where(np.abs(report.z) > 1e-9, zeta, np.inf)))
            stable = report.stable
            peaks = ' '.join(f'{v:.4f}' for v in report.peak_error_rad) if stable else 'unstable'
            print(
                f'{i:>4} {case.name:<13} {report.spectral_radius:>9.5f} '
                f'{report.slowest_decay_per_s:>9.3f} {zeta[k]:>10.4f} '
                f'{report.frequency_rad_s[k]:>9.1f}  {peaks}'
            )
            worst = max(worst, report.spectral_radius)
            rows.append(
                {
                    'pose': q0.tolist(),
                    'case': case.name,
                    'spectral_radius': report.spectral_radius,
                    'slowest_decay_per_s': report.slowest_decay_per_s,
                    'least_damping_ratio': float(zeta[k]),
                    'least_damped_rad_s': float(report.frequency_rad_s[k]),
                    'peak_error_rad': report.peak_error_rad.tolist() if stable else None,
                    'peak_torque_nm': float(np.max(report.peak_torque_nm)) if stable else None,
                }
            )
            if i == len(poses) - 1:
                final[case.name] = (loop, report)
    stable = worst < 1.0
    print(
        f'worst max |z| = {worst:.5f}: {"stable" if stable else "UNSTABLE"} at every pose and case'
        if stable
        else f'worst max |z| = {worst:.5f}: UNSTABLE'
    )
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {'files': [str(f) for f in files], 'rows': rows, 'worst_spectral_radius': worst},
                indent=1,
            )
            + '\n'
        )
    if args.out is not None:
        from twin_analysis.control_figures import pole_map, step_figure

        name = structure.parameter_set
        written = [
            pole_map(
                {k: r for k, (_l, r) in final.items()},
                f'closed-loop eigenvalues at the final pose ({name})',
                args.out / f'{name}-poles.png',
            )
        ]
        responses = {}
        for label, (loop, _r) in final.items():
            if _r.stable:
                t, e, _tau = loop.step_response(args.joint, args.torque, 1.5)
                responses[f'{label}, link side'] = (t, e)
        loop = final['no load'][0]
        if final['no load'][1].stable:
            t, e, _tau = loop.step_response(args.joint, args.torque, 1.5, side='motor')
            responses['no load, motor side'] = (t, e)
        written.append(
            step_figure(
                responses,
                f'e after a {args.torque:g} N m step on joint '
                f'{args.joint}, linearised at the final pose ({name})',
                args.out / f'{name}-step.png',
            )
        )
        print('wrote ' + ', '.join(str(p) for p in written), file=sys.stderr)
    return 0 if stable else 1


def _tune(args) -> int:
    import numpy as np
    from twin_bringup.scenarios import param_files, structure_file
    from twin_controller.analysis import PAPER_CASES, close_loop, open_loop
    from twin_controller.design import DesignSpace, Requirements, design
    from twin_description.structure import StructuralParams

    structures = [StructuralParams.from_files(structure_file(p)) for p in args.params]
    files = param_files(args.params[0], 'no_load')
    _structure, config = _config(files)
    poses = _poses(files, args.poses)
    defaults = DesignSpace()
    space = DesignSpace(
        lambdas=args.lambdas or defaults.lambdas,
        zetas=args.zetas or defaults.zetas,
        integral_rates=args.integral_rates or defaults.integral_rates,
        motor_damping_rates=args.motor_damping_rates,
    )
    req = Requirements(
        min_decay_per_s=args.min_decay,
        gain_margin=args.gain_margin,
        delay_robust=args.delay_robust,
        torque_limit_nm=args.torque_limit,
        integral_limit=float(np.max(config.integral_limit_rad_s)),
    )
    if req.gain_margin < 1.0:
        raise ValueError(f'--gain-margin: expected >= 1, found {req.gain_margin}')
    result = design(
        structures,
        poses,
        PAPER_CASES,
        space,
        req,
        config.control_period_s,
        config.rotor_inertia_in_model,
    )
    n = len(result.candidates)
    print(
        f'{n} candidates on {", ".join(result.structures)} x {len(poses)} poses x '
        f'{len(PAPER_CASES)} cases; {len(result.feasible)} feasible (decay >= '
        f'{req.min_decay_per_s:g} 1/s, gain margin {req.gain_margin:g}, '
        f'{"delay robust, " if req.delay_robust else ""}torque <= {req.torque_limit_nm:g} N m)'
    )
    print(
        f'{"lambda":>7} {"zeta":>5} {"lam_i":>6} {"beta":>7} {"max |z|":>8} '
        f'{"margin":>8} {"delayed":>8} {"tau N m":>8}  worst peak |e| per joint [rad]'
    )
    for c in sorted(result.feasible, key=lambda c: c.objective)[:10]:
        print(
            f'{c.lam:>7g} {c.zeta:>5g} {c.lam_i:>6g} {c.beta:>7g} {c.spectral_radius:>8.5f} '
            f'{c.margin_radius:>8.5f} {c.delayed_radius:>8.5f} {c.peak_torque_nm:>8.1f}  '
            + ' '.join(f'{v:.4f}' for v in c.peak_error_rad)
        )
    reasons: dict[str, int] = {}
    for c in result.candidates:
        if not c.feasible:
            key = c.reason.split(' (')[0].split(' = ')[0].split(' >')[0]
            reasons[key] = reasons.get(key, 0) + 1
    for key, count in sorted(reasons.items(), key=lambda kv: -kv[1]):
        print(f'  rejected: {count:>4} x {key}')
    best = result.best
    if best is None:
        print('no feasible candidate', file=sys.stderr)
        return 1
    gains = best.gains(structures[0], config.rotor_inertia_in_model)
    print(
        f'best: lambda {best.lam:g} rad/s, zeta {best.zeta:g}, lambda_i {best.lam_i:g} 1/s, '
        f'beta {best.beta:g} 1/s -> Kp {gains.kp[0]:g} 1/s^2, Kv {gains.kv[0]:g} 1/s, '
        f'Ki {gains.ki[0]:g} 1/s^3, B_c {np.round(gains.motor_damping_nms_per_rad, 7).tolist()}'
    )
    if args.write is not None:
        lines = [
            '# Written by `twin ' + ' '.join(sys.argv[1:]) + '` (closed-loop design,',
            '# twin_controller/design.py); apply after controller.yaml.',
            'controller_node:',
            '  ros__parameters:',
            '    controller:',
        ]
        for key, values in (
            ('kp', gains.kp),
            ('kv', gains.kv),
            ('ki', gains.ki),
            ('motor_damping', gains.motor_damping_nms_per_rad),
        ):
            lines.append(f'      {key}: [{", ".join(repr(float(v)) for v in values)}]')
        args.write.write_text('\n'.join(lines) + '\n')
        print(f'wrote {args.write}', file=sys.stderr)
    if args.out is not None:
        from twin_analysis.control_figures import margin_figure

        args.out.mkdir(parents=True, exist_ok=True)
        lambdas = np.geomspace(min(space.lambdas) / 2, max(space.lambdas) * 2, 25)
        curves = {}
        for si, structure in enumerate(structures):
            plants = {
                case.name: [
                    open_loop(
                        structure,
                        q0,
                        config.control_period_s,
                        payload=case.payload,
                        payload_known=case.payload_known,
                    )
                    for q0 in poses
                ]
                for case in PAPER_CASES
            }
            for case, loops in plants.items():
                values = []
                for lam in lambdas:
                    probe = type(best)(**{**best.__dict__, 'lam': float(lam)})
                    g = probe.gains(structure, config.rotor_inertia_in_model)
                    rho = max(
                        float(np.max(np.abs(np.linalg.eigvals(close_loop(p, g).A)))) for p in loops
                    )
                    values.append(-math.log(rho) / config.control_period_s)
                curves[f'{result.structures[si]}, {case}'] = values
        path = margin_figure(
            curves,
            lambdas,
            best.lam,
            f'margin over lambda (zeta {best.zeta:g}, lambda_i {best.lam_i:g}'
            f' 1/s, beta {best.beta:g} 1/s)',
            args.out / 'margin_lambda.png',
        )
        (args.out / 'candidates.json').write_text(
            json.dumps(
                [
                    {
                        **{k: v for k, v in c.__dict__.items() if k != 'peak_error_rad'},
                        'peak_error_rad': [
                            None if not math.isfinite(v) else v for v in c.peak_error_rad.tolist()
                        ],
                    }
                    for c in result.candidates
                ],
                indent=1,
                default=float,
            )
            + '\n'
        )
        print(f'wrote {path}, {args.out / "candidates.json"}', file=sys.stderr)
    return 0
