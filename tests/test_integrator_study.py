"""The integrator study's error bounds (twin_analysis.integrator_study), on a short run:
Rosenbrock-W at 1 and 2 sub-steps stays within the accuracy budget of the closed loop
against the fine RK4 reference, converges with the sub-step, and is what the budget picks."""

from twin_analysis.integrator_study import BUDGET_ABS_RAD, format_study, run_study


def test_default_integrator_is_within_the_budget():
    study = run_study(
        methods=(('rosenbrock_w', 1), ('rosenbrock_w', 2)),
        free_s=0.1,
        closed_s=0.6,
        runs=(('no_load', 'regression'),),
    )
    run = study['runs']['no_load/regression']
    assert run['held'] and 0 < run['tracking_error_rad'] < 1e-3  # the arm moved, tracked
    one, two = study['methods']
    assert two['closed_error_rad']['no_load/regression'] < BUDGET_ABS_RAD
    assert two['closed_error_rad']['no_load/regression'] < run['budget_rad']
    assert two['free_error_rad'] < 1e-4
    # 1 -> 2 sub-steps: at least 2x smaller errors (second order, some order reduction).
    assert one['free_error_rad'] > 2 * two['free_error_rad']
    assert (
        one['closed_error_rad']['no_load/regression']
        > 2 * two['closed_error_rad']['no_load/regression']
    )
    assert two['qualifies']
    qualifying = [m for m in study['methods'] if m['qualifies']]
    assert study['default'] == min(qualifying, key=lambda m: m['us_per_period'])['method']
    assert 'rosenbrock_w/2' in format_study(study)
