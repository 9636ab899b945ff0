"""Robust optima and the smooth path of a two-stop schedule, against brute force.

And the study that feeds them, on a grid small enough to check cell by cell against the
c_1 = c_2 study.
"""

import itertools

from hypothesis import given, strategies as st
import numpy as np
import pytest
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.studies import studies
from rotor_impact_sim.studies.clearance_path import neighbourhood_worst, smooth_path
from rotor_impact_sim.studies.runner import Runner, RunSettings


def test_neighbourhood_worst_is_the_max_over_the_clipped_window():
    generator = np.random.default_rng(4)
    p2p = generator.uniform(1e-3, 1e-2, size=(3, 5, 4))
    p2p[1, 2, 3] = np.nan  # a failed run
    for k in (0, 1, 2):
        worst = neighbourhood_worst(p2p, k)
        for w, i, j in itertools.product(range(3), range(5), range(4)):
            window = p2p[w, max(i - k, 0):i + k + 1, max(j - k, 0):j + k + 1]
            expected = np.inf if np.isnan(window).any() else window.max()
            assert worst[w, i, j] == expected


@given(st.integers(1, 5), st.integers(1, 5), st.integers(0, 10 ** 12), st.integers(0, 99))
def test_a_neighbourhood_past_the_grid_is_the_whole_grid(n_upper, n_lower, k, seed):
    """Any --neighbourhood is usable: beyond the grid's edges it holds no further cell."""
    p2p = np.random.default_rng(seed).uniform(1e-3, 1e-2, size=(2, n_upper, n_lower))
    reach = min(k, max(n_upper, n_lower) - 1)

    def window_max(w, i, j):
        return p2p[w, max(i - reach, 0):i + reach + 1, max(j - reach, 0):j + reach + 1].max()
    expected = np.array([[[window_max(w, i, j) for j in range(n_lower)] for i in range(n_upper)]
                         for w in range(2)])
    assert np.array_equal(neighbourhood_worst(p2p, k), expected)


def test_a_cliff_next_to_the_best_cell_moves_the_robust_choice():
    # One omega: the best cell (0.5 mm) borders a cliff (20 mm); a plateau of 1 mm lies apart.
    p2p = np.full((1, 5, 5), 5e-3)
    p2p[0, 0, 0], p2p[0, 0, 1] = 0.5e-3, 20e-3
    p2p[0, 2:5, 2:5] = 1e-3
    upper, lower = smooth_path(neighbourhood_worst(p2p, 1), np.arange(5.0), np.arange(5.0))
    assert (upper[0], lower[0]) == (3, 3)  # the middle of the plateau
    upper, lower = smooth_path(neighbourhood_worst(p2p, 0), np.arange(5.0), np.arange(5.0))
    assert (upper[0], lower[0]) == (0, 0)


@pytest.mark.parametrize('penalty', [0.0, 0.3, 3.0, 1e3])
def test_smooth_path_is_the_exact_optimum_over_every_path(penalty):
    generator = np.random.default_rng(7)
    cost = generator.uniform(0.0, 1.0, size=(4, 2, 3))
    upper, lower = np.array([0.0, 1.0]), np.array([0.0, 0.5, 2.0])
    cells = list(itertools.product(range(2), range(3)))

    def total(path):
        value = sum(cost[k][cell] for k, cell in enumerate(path))
        moves = sum(abs(upper[a[0]] - upper[b[0]]) + abs(lower[a[1]] - lower[b[1]])
                    for a, b in zip(path, path[1:]))
        return value + penalty * moves
    best = min(itertools.product(cells, repeat=4), key=total)
    got_upper, got_lower = smooth_path(cost, upper, lower, penalty)
    got = tuple(zip(got_upper.tolist(), got_lower.tolist()))
    assert total(got) == pytest.approx(total(best))
    if penalty == 0.0:
        flat = cost.reshape(4, -1).argmin(axis=1)
        assert got == tuple((f // 3, f % 3) for f in flat)
    if penalty == 1e3:
        assert len(set(got)) == 1  # moving never pays


def test_smooth_path_refuses_bad_input():
    with pytest.raises(ValueError, match='cost must be'):
        smooth_path(np.zeros((2, 2, 2)), [1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match='change_penalty must be >= 0'):
        smooth_path(np.zeros((2, 1, 1)), [1.0], [1.0], -1.0)
    with pytest.raises(ValueError, match='omega index 1: no clearance pair'):
        smooth_path(np.array([[[1.0]], [[np.inf]]]), [1.0], [1.0])
    with pytest.raises(ValueError, match='neighbourhood must be >= 0'):
        neighbourhood_worst(np.zeros((1, 1, 1)), -1)


def test_pair_study_agrees_with_the_symmetric_study_on_the_diagonal():
    base = ModelParameters(impact_mass=25.0, coupling_damping=0.0)
    settings = RunSettings(t_end=2.0, window_start=1.0)
    omegas, clearances = [100.0, 115.0], [0.004, 0.006]
    runner = Runner()
    pairs = studies.optimal_clearance_pairs(runner, base, omegas, clearances, settings,
                                            neighbourhood=0, change_penalty=0.0)
    symmetric = studies.optimal_clearance(runner, base, omegas, clearances, settings)
    assert pairs['p2p'].shape == (2, 2, 2)
    for i in range(2):
        np.testing.assert_allclose(pairs['p2p'][:, i, i], symmetric['p2p'][:, i], rtol=1e-12)
    np.testing.assert_allclose(pairs['no_stop_p2p'], symmetric['no_stop_p2p'], rtol=1e-12)
    # Without neighbourhood and penalty the choice is the plain per-omega minimum.
    np.testing.assert_allclose(pairs['best_p2p'], pairs['p2p'].reshape(2, -1).min(axis=1))
    document = studies.pair_schedule_document(pairs, base, settings)
    assert document['policy'] == 'linear'
    assert [e['upper_clearance'] for e in document['schedule']] == \
        pairs['best_upper_clearance'].tolist()


def test_variants_score_each_pair_by_its_mean_p2p_over_the_models():
    base = ModelParameters(impact_mass=25.0, coupling_damping=0.0)
    settings = RunSettings(t_end=2.0, window_start=1.0)
    omegas, clearances = [96.0, 104.0], [0.002, 0.004, 0.008]
    runner = Runner()
    variants = (('impact_mass', 0.85), ('suspension_stiffness', 1.1))
    robust = studies.optimal_clearance_pairs(runner, base, omegas, clearances, settings,
                                             neighbourhood=0, change_penalty=0.0,
                                             variants=variants)
    alone = [studies.optimal_clearance_pairs(runner, model, omegas, clearances, settings,
                                             neighbourhood=0, change_penalty=0.0)
             for model in [base] + studies.variant_parameters(base, variants)]
    assert [model.impact_mass for model in studies.variant_parameters(base, variants)] == \
        [25.0 * 0.85, 25.0]
    # The entries describe the model; the choice is by the mean over the three.
    np.testing.assert_array_equal(robust['p2p'], alone[0]['p2p'])
    np.testing.assert_array_equal(robust['no_stop_p2p'], alone[0]['no_stop_p2p'])
    design = np.mean([result['p2p'] for result in alone], axis=0)
    np.testing.assert_allclose(robust['design_p2p'], design, rtol=1e-12)
    cells = design.reshape(2, -1).argmin(axis=1)
    chosen = [(clearances[c // 3], clearances[c % 3]) for c in cells]
    assert list(zip(robust['best_upper_clearance'], robust['best_lower_clearance'])) == chosen
    document = studies.pair_schedule_document(robust, base, settings)
    assert document['selection']['robust_to'] == [{'impact_mass': 0.85},
                                                  {'suspension_stiffness': 1.1}]
    assert 'mean casing p2p over the model below and 2 variants' in document['description']
    assert 'robust_to' not in studies.pair_schedule_document(alone[0], base,
                                                             settings)['selection']


NAMES = sorted(set(studies.PARAMETER_SPECS) - set(studies.GRID_PARAMETERS))
FACTORS = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False, allow_infinity=False)


@given(st.sampled_from(NAMES), st.lists(FACTORS, min_size=1, max_size=4))
def test_variants_parse_back_as_written(name, factors):
    text = f'{name}=' + ','.join(repr(factor) for factor in factors)
    assert studies.parse_variants(text) == tuple((name, factor) for factor in factors)


@given(st.text(max_size=40))
def test_variant_text_is_parsed_or_refused_naming_it(text):
    try:
        variants = studies.parse_variants(text)
    except ValueError as error:
        assert repr(text) in str(error)
    else:
        assert variants and all(name in NAMES and factor > 0 for name, factor in variants)


@pytest.mark.parametrize('text, reason', [
    ('impact_mass', 'expected NAME=FACTOR'),
    ('mass=1.1', "'mass' is not a model parameter"),
    ('upper_clearance=1.1', 'set by the grid'),
    ('impact_mass=1.1,', "factor '' is not a number"),
    ('impact_mass=-1', 'must be a finite number > 0'),
    ('impact_mass=nan', 'must be a finite number > 0'),
])
def test_bad_variants_are_refused_saying_why(text, reason):
    with pytest.raises(ValueError, match=reason):
        studies.parse_variants(text)
    with pytest.raises(ValueError, match='the variant impact_mass x 1e'):
        studies.variant_parameters(ModelParameters(), [('impact_mass', 1e9)])
