"""rosbag2-compatible MCAP bags without ROS: writing, reading, repair, JointState arrays.

May import: core/, and interface/'s ROS-free codec. Must not import: rclpy, nodes/, studies/,
bench/, tools/. The recorder and replay nodes use this package; analysis code reads bags with
it on a machine without ROS:

    from rotor_impact_sim.bag import read_joint_states
    casing = read_joint_states('my_bag')['/casing/state'].joint('casing')

See docs/recorder.md for the bag layout and the commands.
"""


from rotor_impact_sim.bag.bag_writer import (BagPathError, BagWriter, default_bag_directory,
                                             validate_output_directory)
from rotor_impact_sim.bag.joint_states import (JointSeries, JointStateSeries,
                                               read_joint_states)
from rotor_impact_sim.bag.mcap_file import BagMessage
from rotor_impact_sim.bag.mcap_writer import BagWriteError
from rotor_impact_sim.bag.qos import QosProfile
from rotor_impact_sim.bag.reader import BagReader, IncompleteBagError

__all__ = ['BagMessage', 'BagPathError', 'BagReader', 'BagWriteError', 'BagWriter',
           'default_bag_directory',
           'IncompleteBagError', 'JointSeries', 'JointStateSeries', 'QosProfile',
           'read_joint_states', 'validate_output_directory']
