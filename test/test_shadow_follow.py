"""The shadow following a machine: reordering, the attribution of a drift, changing speed."""

import math

import numpy as np
import pytest

from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import Simulation, TICK, TICK_COLUMNS
from rotor_impact_sim.shadow.observer import S_WAITING
from rotor_impact_sim.shadow.tracker import Shadow, ShadowSettings

PERIOD = 1e-3


def machine(params, seconds, change_time=None, changed=None):
    """Rows of TICK_COLUMNS every millisecond; the machine's parameters change at change_time."""
    sim = Simulation(params)
    rows = np.empty((int(round(seconds / PERIOD)), len(TICK_COLUMNS)))
    for k in range(rows.shape[0]):
        if changed is not None and abs(sim.t - change_time) < 0.5 * PERIOD:
            sim.set_parameters(changed)
        sim.advance_to((k + 1) * PERIOD, rows[k])
    return rows


def samples(rows, noise, seed):
    """(t, baseplate, rotor, casing) per row, the displacements with white noise [m]."""
    rng = np.random.default_rng(seed)
    out = []
    for row in rows:
        out.append((row[TICK['t']],
                    (row[TICK['baseplate_position']] + noise * rng.standard_normal(),
                     row[TICK['baseplate_velocity']] + 100 * noise * rng.standard_normal()),
                    (row[TICK['rotor_angle']], row[TICK['rotor_speed']]),
                    row[TICK['casing_position']] + noise * rng.standard_normal()))
    return out


def shadow_for(params, **settings):
    shadow = Shadow(params, ShadowSettings(**settings))
    shadow.set_clearances(params.upper_clearance, params.lower_clearance)
    return shadow


@pytest.fixture(scope='module')
def unchanged_samples():
    return samples(machine(ModelParameters(), 1.0), 5e-6, seed=3)


def follow(shadow, fed):
    record = []
    for t, baseplate, rotor, casing in fed:
        shadow.feed(t, baseplate, rotor, casing)
        record.append((shadow.t, shadow.innovation))
    return np.array(record)


def test_samples_out_of_order_are_taken_in_order_of_their_stamps(unchanged_samples):
    params = ModelParameters()
    in_order = shadow_for(params)
    follow(in_order, unchanged_samples)
    # Swap neighbours: each pair arrives late by one sample, within the reorder window.
    swapped = list(unchanged_samples)
    for k in range(0, len(swapped) - 1, 2):
        swapped[k], swapped[k + 1] = swapped[k + 1], swapped[k]
    reordered = shadow_for(params)
    follow(reordered, swapped)
    assert reordered.stale == 0
    assert reordered.t == in_order.t
    np.testing.assert_array_equal(reordered.packed, in_order.packed)
    np.testing.assert_array_equal(reordered.kept_rows(-math.inf, math.inf),
                                  in_order.kept_rows(-math.inf, math.inf))


def test_late_and_repeated_samples_are_stale_and_left_out(unchanged_samples):
    shadow = shadow_for(ModelParameters(), reorder_window=0.0)
    follow(shadow, unchanged_samples[:100])
    t = shadow.t
    assert not shadow.feed(*unchanged_samples[50])  # older than the last taken
    assert not shadow.feed(*unchanged_samples[99])  # the same stamp again
    assert shadow.stale == 2 and shadow.t == t
    waiting = shadow_for(ModelParameters(), reorder_window=0.01)
    follow(waiting, unchanged_samples[:100])
    assert not waiting.feed(*unchanged_samples[95])  # repeats one still waiting
    assert waiting.stale == 1
    with pytest.raises(ValueError, match='finite stamp'):
        shadow.feed(math.nan)


def test_a_burst_beyond_the_waiting_room_loses_nothing(unchanged_samples):
    # Newest first, a whole second of samples: more than wait; the earliest go at once.
    params = ModelParameters()
    shadow = shadow_for(params, reorder_window=0.002)
    first = unchanged_samples[:300]
    follow(shadow, first[:1] + first[:0:-1])
    taken = shadow.kept_rows(-math.inf, math.inf)
    waiting = shadow.shadow_state[S_WAITING]
    assert shadow.stale + taken.shape[0] + 1 + waiting == 300  # the first started it
    assert np.all(np.diff(taken[:, 0]) > 0.0)


def test_a_worn_stop_is_named_as_the_stop():
    params = ModelParameters()
    worn = params.replace(upper_clearance=params.upper_clearance + 0.5e-3)
    rows = machine(params, 10.0, change_time=7.0, changed=worn)
    shadow = shadow_for(params, settle_time=5.0, attribution_delay=1.0)
    follow(shadow, samples(rows, 5e-6, seed=28))
    status = shadow.status()
    assert 7.0 <= status.detection_time < 7.5
    assert status.attribution.parameter == 'upper_clearance'
    assert abs(status.attribution.change - 0.5e-3) < 0.05e-3
    # The change time estimated just after the first hit on the worn stop (the CUSUM's last
    # zero can lag so): the refit must still begin before it, or it begins from an impact
    # body that the old model bounced off the old stop.
    t = rows[:, TICK['t']]
    hits = t[(t > 7.0) & (rows[:, TICK['upper_contact_force']] != 0.0)]
    late = shadow.attribute(hits[0] + 0.005, status.detection_time + 1.0)
    assert late.parameter == 'upper_clearance'
    assert abs(late.change - 0.5e-3) < 0.05e-3
