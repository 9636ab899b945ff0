"""Bags of simulated runs as the recorder writes them, with resets, gaps and other ends.

Offline (no DDS): the simulator's ticks (calibration_study.simulated_ticks) written as the
casing, impact-body and baseplate JointStates, each stretch of ticks received at the times
given, so that a bag can hold a reset, a second publisher or dropped ticks.
"""

from functools import lru_cache

import numpy as np
from rotor_impact_sim.bag import BagWriter, QosProfile
from rotor_impact_sim.bag.message_definitions import full_text
from rotor_impact_sim.core.excitation import ExcitationProfile
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import TICK
from rotor_impact_sim.interface.codec import OneJointState
from rotor_impact_sim.studies import calibration_study

JOINT_STATE = 'sensor_msgs/msg/JointState'
COLUMNS = {'casing': ('casing_position', 'casing_velocity'),
           'impact_body': ('impact_body_position', 'impact_body_velocity'),
           'baseplate': ('baseplate_position', 'baseplate_velocity')}
EPOCH_NS = 1_700_000_000 * 10 ** 9


@lru_cache(maxsize=None)
def ticks(omega: float = 100.0, clearance: float = 0.006, seconds: float = 12.0,
          rise_rate: float = 5.0) -> np.ndarray:
    """Return the simulator's rows (TICK columns) at 1 kHz from t = 0 of one constant-omega run."""
    params = ModelParameters().replace(excitation_frequency=omega, upper_clearance=clearance,
                                       lower_clearance=clearance,
                                       excitation_rise_rate=rise_rate)
    rows = calibration_study.simulated_ticks(params, ExcitationProfile('constant', omega),
                                             seconds)
    rows.flags.writeable = False
    return rows


def write_bag(directory, stretches, namespace=''):
    """Write stretches [(rows, receive time of the first [s])] of ticks as one bag; return it.

    Each stretch's messages are received one tick apart (its stamps' steps), in the order of
    their receive times across stretches (two stretches that overlap interleave, as two
    publishers do).
    """
    prefix = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
    bag = BagWriter(directory)
    messages = []
    try:
        channels = {joint: bag.add_topic(f'{prefix}{joint}/state', JOINT_STATE,
                                         [QosProfile(depth=10)], '', full_text(JOINT_STATE))
                    for joint in COLUMNS}
        for rows, received in stretches:
            stamps = np.round(rows[:, TICK['t']] * 1e9).astype(np.int64)
            receipts = EPOCH_NS + round(received * 1e9) + (stamps - stamps[0])
            for joint, (position, velocity) in COLUMNS.items():
                codec = OneJointState(joint)
                messages += [(int(r), channels[joint], codec.encode(int(s), p, v, 0.0))
                             for r, s, p, v in zip(receipts, stamps, rows[:, TICK[position]],
                                                   rows[:, TICK[velocity]])]
        messages.sort(key=lambda message: message[0])
        for receipt, channel, data in messages:
            bag.write(channel, receipt, receipt, data)
    finally:
        bag.close()
    return directory
