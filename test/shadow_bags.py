"""A short recording of a machine whose upper stop wears at a known time, for the shadow tests.

The machine is core's Simulation at the model's defaults; at CHANGE_TIME its upper gap grows
by WEAR while its clearance/state still reports the model's clearance. Its states are written
as the simulator publishes them (one JointState per joint, stamped with simulated time), with
seeded sensor noise on the displacements, through the package's BagWriter.
"""

import numpy as np
from rotor_impact_sim.bag import BagWriter, QosProfile
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import Simulation, TICK, TICK_COLUMNS
from rotor_impact_sim.interface.codec import OneJointState

CHANGE_TIME = 11.0  # s: one second after the shadow's detector is armed
DURATION = 14.5  # s: the attribution (2 s after the alarm) lies inside the recording
WEAR = 0.5e-3  # m
NOISE = 5e-6  # m of sensor noise on the displacements
T0 = 1_750_000_000_000_000_000  # ns: the recorder's receive time of the first tick


def clearance_cdr(upper, lower):
    """Return a Float64MultiArray [c_1, c_2] as CDR bytes, serialized by rclpy."""
    from rclpy.serialization import serialize_message
    from rotor_impact_sim.interface.ros_conversions import clearance_message
    return serialize_message(clearance_message(upper, lower))


def write_drift_bag(directory, namespace='/machine', seed=28, duration=DURATION,
                    change_time=CHANGE_TIME):
    """Write the bag; return the ModelParameters of the model (the machine before the wear)."""
    params = ModelParameters()
    worn = params.replace(upper_clearance=params.upper_clearance + WEAR)
    rng = np.random.default_rng(seed)
    sim = Simulation(params)
    row = np.empty(len(TICK_COLUMNS))
    bag = BagWriter(directory, compression='none')
    prefix = namespace.rstrip('/')
    state_topics = {joint: bag.add_topic(f'{prefix}/{joint}/state', 'sensor_msgs/msg/JointState',
                                         [QosProfile(depth=1000)])
                    for joint in ('casing', 'rotor', 'baseplate')}
    clearance = bag.add_topic(f'{prefix}/clearance/state', 'std_msgs/msg/Float64MultiArray',
                              [QosProfile(depth=1, durability='transient_local')])
    codecs = {joint: OneJointState(joint) for joint in state_topics}
    bag.write(clearance, T0, T0, clearance_cdr(params.upper_clearance, params.lower_clearance))
    for k in range(1, int(round(duration * 1000)) + 1):
        t = k * 1e-3
        if abs(sim.t - change_time) < 0.5e-3:
            sim.set_parameters(worn)
        sim.advance_to(t, row)
        stamp = k * 1_000_000
        values = {'casing': (row[TICK['casing_position']] + NOISE * rng.standard_normal(),
                             row[TICK['casing_velocity']], 0.0),
                  'rotor': (row[TICK['rotor_angle']], row[TICK['rotor_speed']], 0.0),
                  'baseplate': (row[TICK['baseplate_position']] + NOISE * rng.standard_normal(),
                                row[TICK['baseplate_velocity']]
                                + 5e-4 * rng.standard_normal(), 0.0)}
        for offset, joint in enumerate(('casing', 'rotor', 'baseplate')):
            log_time = T0 + stamp + 10_000 * offset
            bag.write(state_topics[joint], log_time, log_time,
                      codecs[joint].encode(stamp, *values[joint]))
    bag.close()
    return params
