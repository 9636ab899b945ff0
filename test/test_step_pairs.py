"""The step study: one pair per omega, every choice; its runs, its verdict and its section."""

import numpy as np
import pytest
from rotor_impact_sim.control.settings import ControllerSettings
from rotor_impact_sim.studies.control.scenario import (run_fixed, Scenario, scenario_parameters,
                                                       SCENARIOS, score)
from rotor_impact_sim.studies.control.step_pairs import (choice_run, closest_choice, first_stretch,
                                                         goal, section_markdown, STEP_DELAY,
                                                         two_levels)

SHORT_STEP = Scenario('step', (1.0, 1.0, 2.0, 2.0), (105.0, 135.0, 135.0, 105.0), (0.5, 3.0),
                      'a short step there and back')


def test_the_step_scenario_has_two_levels_and_a_ramp_is_refused():
    assert two_levels(SCENARIOS['step']) == (105.0, 135.0, [20.0, 40.0])
    with pytest.raises(ValueError, match='omega constant between steps and two values'):
        two_levels(SCENARIOS['ramp'])
    three = Scenario('three', (1.0, 1.0, 2.0, 2.0), (105.0, 135.0, 135.0, 120.0), (0.5, 3.0), '')
    with pytest.raises(ValueError, match='two values'):
        two_levels(three)


def test_a_choice_holds_its_pair_for_the_delay_then_moves_at_max_rate_to_the_other():
    settings = ControllerSettings()
    first, second = (0.005, 0.006), (0.004, 0.003)
    run = choice_run(scenario_parameters(), SHORT_STEP, first, second, settings)
    step = settings.max_rate * settings.control_period
    for t_step, held, target in ((1.0, first, second), (2.0, second, first)):
        span = (run.t > t_step) & (run.t < t_step + 1.0)
        t, c = run.t[span], run.clearance[span]
        assert np.all(c[t < t_step + STEP_DELAY - 1e-9] == held)
        assert np.all(np.abs(np.diff(c, axis=0)) <= step + 1e-12)
        moves = np.nonzero(np.any(np.diff(c, axis=0) != 0, axis=1))[0]
        assert np.allclose(np.diff(t[moves + 1]), settings.control_period)
        assert t[moves[0] + 1] == pytest.approx(t_step + STEP_DELAY, abs=1.5e-3)
        assert np.allclose(c[-1], target, atol=1e-12)


def test_a_choice_of_one_pair_twice_is_the_fixed_run_of_that_pair():
    params = scenario_parameters()
    run = choice_run(params, SHORT_STEP, (0.004, 0.003), (0.004, 0.003))
    fixed = run_fixed(params, SHORT_STEP, (0.004, 0.003))
    assert np.array_equal(run.t, fixed.t)
    assert np.allclose(run.casing, fixed.casing, rtol=0, atol=1e-7)
    assert score(run, SHORT_STEP)[:2] == pytest.approx(score(fixed, SHORT_STEP)[:2], rel=1e-3)


def test_choices_that_share_a_first_stretch_do_not_disturb_each_other():
    params = scenario_parameters()
    start = first_stretch(params, SHORT_STEP, (0.005, 0.006))
    alone = choice_run(params, SHORT_STEP, (0.005, 0.006), (0.004, 0.003))
    choice_run(params, SHORT_STEP, (0.005, 0.006), (0.001, 0.02), start=start)
    shared = choice_run(params, SHORT_STEP, (0.005, 0.006), (0.004, 0.003), start=start)
    assert np.array_equal(alone.casing, shared.casing)
    assert np.array_equal(alone.clearance, shared.clearance)


def _row(mean, worst):
    return {'mean': mean * 1e-3, 'worst': worst * 1e-3, 'worst_end_s': 0.0, 'impacts': 0}


def _study(scores_a, scores_b):
    """Two plants, one fixed setting of each kind, two choices; scores in mm."""
    fixed = {'fixed 4 mm': _row(3.0, 6.0), 'fixed 4/3 mm': _row(2.9, 5.0)}
    a, b = ((0.005, 0.006), (0.004, 0.003)), ((0.001, 0.017), (0.001, 0.002))

    def m(scores):
        return tuple(value * 1e-3 for value in scores)
    return {'nominal': {'fixed': fixed, 'choices': {a: m(scores_a[0]), b: m(scores_b[0])}},
            'b x2': {'fixed': fixed, 'choices': {a: m(scores_a[1]), b: m(scores_b[1])}}}


def test_the_goal_is_below_the_least_mean_and_the_least_worst_of_the_fixed_settings():
    fixed = _study([(1, 1)] * 2, [(1, 1)] * 2)['nominal']['fixed']
    assert goal(fixed) == pytest.approx((2.9e-3, 5.0e-3))


def test_the_section_names_a_choice_that_meets_the_goal_on_every_plant():
    result = _study([(2.0, 4.0), (2.5, 4.5)], [(1.0, 5.5), (1.0, 4.0)])
    choice, excess = closest_choice(result)
    assert choice == ((0.005, 0.006), (0.004, 0.003)) and excess == pytest.approx(4.5 / 5.0)
    text = '\n'.join(section_markdown(result, 10.0, 2))
    assert '| nominal | 2.90; 5.00 | 1 of 2 | 5/6; 4/3:' in text
    assert 'meets the goal on all of them' in text and 'no schedule' not in text


def test_the_section_says_no_schedule_wins_when_no_choice_meets_the_goal_everywhere():
    result = _study([(2.0, 4.0), (2.5, 5.5)], [(1.0, 6.0), (1.0, 4.0)])
    choice, excess = closest_choice(result)
    assert choice == ((0.005, 0.006), (0.004, 0.003)) and excess == pytest.approx(1.1)
    text = '\n'.join(section_markdown(result, 10.0, 2))
    assert 'is 10.0 % over the goal on one of them' in text
    assert 'no schedule of one pair per omega wins the step on all of them' in text


@pytest.mark.parametrize('argv, problem', [
    (['--step-pairs', 'nominal', '--plants', 'all'], 'one at a time'),
    (['--step-pairs', 'k_1 +11 %'], "--step-pairs: unknown 'k_1 +11 %'"),
    (['--step-pairs', 'nominal', '--scenarios', 'ramp'], 'the step scenario only'),
    (['--step-pairs', 'nominal', '--schedule', 'x.yaml'], 'runs no schedule')])
def test_analyze_control_refuses_a_step_study_it_cannot_run(capsys, tmp_path, argv, problem):
    from rotor_impact_sim.studies.cli import main
    code = main(['control', '--docs', str(tmp_path), '--out', str(tmp_path / 'out')] + argv)
    assert code == 2 and problem in capsys.readouterr().err
    assert not (tmp_path / 'control.md').exists()
