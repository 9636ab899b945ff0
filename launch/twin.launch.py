"""Launch the rotor impact-damper digital twin: recorder, simulator, controller, Foxglove relay.

    ros2 launch rotor_impact_sim twin.launch.py
    ros2 launch rotor_impact_sim twin.launch.py params_file:=/path/to/params.yaml namespace:=rig1
    ros2 launch rotor_impact_sim twin.launch.py controller_params_file:=/path/to/controller.yaml
    ros2 launch rotor_impact_sim twin.launch.py use_sim_time:=true
    ros2 launch rotor_impact_sim twin.launch.py foxglove:=true foxglove_port:=8765
    ros2 launch rotor_impact_sim twin.launch.py realtime:=0
    ros2 launch rotor_impact_sim twin.launch.py shadow:=true

The simulator's parameters come from the package's config/params.yaml and the controller's
from config/controller.yaml unless params_file / controller_params_file say otherwise;
use_sim_time:=true makes the simulator publish /clock and every node take its time from it. The
recorder writes the run into a bag (record:=false turns it off, bag:=DIR names it);
foxglove:=true also starts the Foxglove relay (foxglove_relay) on
ws://<foxglove_address>:<foxglove_port>. realtime is the simulator's SCHED_FIFO priority, where
the system permits it (the controller's 5 lower, the recorder's 10 lower; 0 = ordinary
scheduling for all), as rotor-impact-twin --realtime-priority sets it. shadow:=true also starts
the shadow node in <namespace>/shadow, following the simulator's measurements with the same
params_file (docs/shadow.md). On machines without
ros2 launch, `rotor-impact-twin` starts the same set of nodes.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from rotor_impact_sim.interface.scheduling_parameters import DEFAULT_PRIORITIES, TWIN_PRIORITY_STEP

PACKAGE = 'rotor_impact_sim'


def priority(realtime, node):
    """Return the realtime_priority of node when the simulator's is `realtime` (0 stays 0).

    As rotor-impact-twin --realtime-priority sets them (scheduling_parameters.twin_priorities).
    """
    below = list(DEFAULT_PRIORITIES).index(node) * TWIN_PRIORITY_STEP
    expression = PythonExpression(['max(1, int(', realtime, f') - {below}) if int(', realtime,
                                   ') else 0'])
    return ParameterValue(expression, value_type=int)


def generate_launch_description():
    """Start the simulator and the controller with their parameter files, in a namespace."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', 'params.yaml')
    default_controller_params = os.path.join(get_package_share_directory(PACKAGE), 'config',
                                             'controller.yaml')
    params_file = LaunchConfiguration('params_file')
    controller_params_file = LaunchConfiguration('controller_params_file')
    namespace = LaunchConfiguration('namespace')
    use_sim_time = LaunchConfiguration('use_sim_time')
    realtime = LaunchConfiguration('realtime')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS parameter file for the simulator'),
        DeclareLaunchArgument('controller_params_file', default_value=default_controller_params,
                              description='ROS parameter file for the controller'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace for all nodes of the twin'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='publish /clock from the simulator and run every '
                                          'node on it'),
        DeclareLaunchArgument('realtime', default_value=str(DEFAULT_PRIORITIES['simulator']),
                              description="the simulator's SCHED_FIFO priority where the "
                                          'system permits it (controller 5 lower, recorder 10 '
                                          'lower); 0 = ordinary scheduling'),
        DeclareLaunchArgument('record', default_value='true',
                              description='record the run into a bag'),
        DeclareLaunchArgument('bag', default_value='',
                              description='bag directory to create '
                                          '(default: rotor_impact_sim[_<namespace>]_'
                                          '<date>-<time>)'),
        DeclareLaunchArgument('foxglove', default_value='false',
                              description='start the Foxglove relay (the twin live in Foxglove '
                                          'without foxglove_bridge)'),
        DeclareLaunchArgument('foxglove_port', default_value='8765',
                              description="TCP port of the Foxglove relay (foxglove_bridge's "
                                          'default)'),
        DeclareLaunchArgument('foxglove_address', default_value='127.0.0.1',
                              description='address the Foxglove relay listens on (0.0.0.0: '
                                          'every interface)'),
        DeclareLaunchArgument('shadow', default_value='false',
                              description='start the shadow node in <namespace>/shadow, '
                                          "following the simulator's measurements"),
        Node(package=PACKAGE, executable='recorder', name='recorder', namespace=namespace,
             parameters=[{'output': LaunchConfiguration('bag'), 'use_sim_time': use_sim_time,
                          'realtime_priority': priority(realtime, 'recorder')}],
             condition=IfCondition(LaunchConfiguration('record')), output='screen',
             emulate_tty=True),
        Node(package=PACKAGE, executable='simulator', name='simulator', namespace=namespace,
             parameters=[params_file, {'use_sim_time': use_sim_time,
                                       'publish_clock': use_sim_time,
                                       'realtime_priority': priority(realtime, 'simulator')}],
             output='screen', emulate_tty=True,
             # The run is the simulation: when it ends (its duration, a failure), the
             # controller and the recorder end with it, as rotor-impact-twin's do, instead of
             # reporting the silence as a lost sensor.
             on_exit=Shutdown(reason='the simulator ended')),
        Node(package=PACKAGE, executable='controller', name='controller', namespace=namespace,
             parameters=[controller_params_file,
                         {'use_sim_time': use_sim_time,
                          'realtime_priority': priority(realtime, 'controller')}],
             output='screen', emulate_tty=True),
        # It only shows the twin: its end, even a failure, leaves the other nodes running. No
        # use_sim_time: it stamps what it sends with the receive time, as the recorder does.
        Node(package=PACKAGE, executable='foxglove_relay', name='foxglove_relay',
             namespace=namespace,
             parameters=[{'port': LaunchConfiguration('foxglove_port'),
                          'address': LaunchConfiguration('foxglove_address')}],
             condition=IfCondition(LaunchConfiguration('foxglove')), output='screen',
             emulate_tty=True),
        # The model from the simulator's own params file: the shadow predicts with it.
        Node(package=PACKAGE, executable='shadow', name='shadow',
             namespace=PythonExpression(["'", namespace, "'.rstrip('/') + '/shadow'"]),
             parameters=[params_file, {'machine_namespace': PythonExpression(
                 ["'/' + '", namespace, "'.strip('/')"]), 'use_sim_time': use_sim_time}],
             condition=IfCondition(LaunchConfiguration('shadow')), output='screen',
             emulate_tty=True),
    ])
