"""The twin's topic names in one place, and the names its diagnostics go by.

Relative names follow the node's namespace, so that `__ns:=/machine1` moves a whole twin.
/diagnostics and /clock are absolute: diagnostic_aggregator, rqt_robot_monitor and every
use_sim_time node read them there whatever the namespace. Two twins then share /diagnostics,
and their statuses tell them apart by name: the node's fully qualified name and the task,
`/machine1/simulator: simulation`, with the hardware_id `rotor_impact_sim/machine1`.

The scene (scene/markers) is drawn in a frame of the twin's own, `<namespace>/base` (`base` in
the root namespace): the machine's site, fixed to the ground at rest, z up. Nothing publishes
a transform for it: a viewer uses it as its fixed frame, and two twins, each in its own frame,
are placed side by side by whoever publishes transforms between them.

What each node publishes, subscribes to and serves is said here too (INTERFACES), for its
--help.
"""

from dataclasses import dataclass
from typing import Tuple

from rclpy.exceptions import InvalidNamespaceException
from rclpy.node import Node
from rclpy.validate_namespace import validate_namespace

from rotor_impact_sim.interface import ros_conversions as conv

STATE_TOPICS = {conv.CASING: 'casing/state', conv.IMPACT_BODY: 'impact_body/state',
                conv.ROTOR: 'rotor/state', conv.BASEPLATE: 'baseplate/state'}
JOINT_STATES = 'joint_states'  # all four joints in one message, when publish_joint_states
CLEARANCE_STATE = 'clearance/state'
CLEARANCE_COMMAND = 'clearance/command'
SCENE_MARKERS = 'scene/markers'  # visualization_msgs/msg/MarkerArray (scene.build_scene)
CASING_P2P = 'casing/p2p'  # std_msgs/msg/Float64: casing max(Y) - min(Y) over a window [m]
EXCITATION_ESTIMATE = '~/excitation_frequency'  # follows a renamed controller
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'
CASING_INNOVATION = 'casing/innovation'  # the shadow's measured - predicted casing Y [m]
SIMULATION_TASK = 'simulation'  # the simulator's diagnostic task
CONTROL_TASK = 'control'  # the controller's
SHADOW_TASK = 'shadow'  # the shadow's
HARDWARE = 'rotor_impact_sim'
SCENE_FRAME = 'base'  # see scene_frame
RMW_UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # rmw's node name for an endpoint not yet placed
UNNAMED_PUBLISHER = 'a node not yet named'
RESET_SERVICE = '~/reset'  # the simulator's
PAUSE_SERVICE = '~/pause'

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
ARRAY_TYPE = 'std_msgs/msg/Float64MultiArray'
FLOAT_TYPE = 'std_msgs/msg/Float64'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
MARKERS_TYPE = 'visualization_msgs/msg/MarkerArray'


@dataclass(frozen=True)
class Endpoint:
    """A topic or service of a node: its name as the node gives it, its type, and a note."""

    name: str  # relative names resolve in the node's namespace, ~/ in the node's name
    type_name: str
    note: str = ''  # when it exists or what it carries, if the name does not say


@dataclass(frozen=True)
class NodeInterface:
    """What a node publishes, subscribes to and serves, besides what every ROS node has."""

    publishes: Tuple[Endpoint, ...] = ()
    subscribes: Tuple[Endpoint, ...] = ()
    services: Tuple[Endpoint, ...] = ()


# The nodes' names, for the modules that name a node without importing it.
SIMULATOR_NODE = 'simulator'
CONTROLLER_NODE = 'controller'
RECORDER_NODE = 'recorder'
FOXGLOVE_RELAY_NODE = 'foxglove_relay'
REPLAY_NODE = 'replay'
SHADOW_NODE = 'shadow'

_STATES = tuple(Endpoint(name, JOINT_STATE_TYPE, f'the {joint} joint, at publish_rate')
                for joint, name in STATE_TOPICS.items())
_THE_TWINS = "those of the node's namespace, /diagnostics and /clock, as found in the graph"
INTERFACES = {
    SIMULATOR_NODE: NodeInterface(
        publishes=_STATES + (
            Endpoint(CLEARANCE_STATE, ARRAY_TYPE, 'the clearances in force [m], latched'),
            Endpoint(SCENE_MARKERS, MARKERS_TYPE, 'at scene_rate, latched'),
            Endpoint(CASING_P2P, FLOAT_TYPE, 'casing peak-to-peak [m]'),
            Endpoint(DIAGNOSTICS, DIAGNOSTICS_TYPE, 'once a second'),
            Endpoint(CLOCK, CLOCK_TYPE, 'simulated time, when publish_clock'),
            Endpoint(JOINT_STATES, JOINT_STATE_TYPE, 'all four joints, when '
                     'publish_joint_states')),
        subscribes=(Endpoint(CLEARANCE_COMMAND, ARRAY_TYPE, 'the clearances to set [m]'),),
        services=(Endpoint(RESET_SERVICE, 'std_srvs/srv/Trigger', 'start again from rest'),
                  Endpoint(PAUSE_SERVICE, 'std_srvs/srv/SetBool', 'pause (true) or resume'))),
    CONTROLLER_NODE: NodeInterface(
        publishes=(Endpoint(CLEARANCE_COMMAND, ARRAY_TYPE, 'the clearances to set [m]'),
                   Endpoint(EXCITATION_ESTIMATE, FLOAT_TYPE, 'estimated omega [rad/s]'),
                   Endpoint(DIAGNOSTICS, DIAGNOSTICS_TYPE, 'once a second')),
        subscribes=(Endpoint(STATE_TOPICS[conv.BASEPLATE], JOINT_STATE_TYPE),
                    Endpoint(STATE_TOPICS[conv.CASING], JOINT_STATE_TYPE),
                    Endpoint(CLEARANCE_STATE, ARRAY_TYPE),
                    Endpoint(DIAGNOSTICS, DIAGNOSTICS_TYPE, "the simulator's end of a run"))),
    RECORDER_NODE: NodeInterface(subscribes=(
        Endpoint("(the twin's topics)", '(each its own type)',
                 f'by default {_THE_TWINS} (the whole graph in the root namespace); topics, '
                 'include and exclude choose others'),)),
    FOXGLOVE_RELAY_NODE: NodeInterface(subscribes=(
        Endpoint("(the twin's topics)", '(each its own type)',
                 f'{_THE_TWINS}, each only while a Foxglove client wants it'),)),
    REPLAY_NODE: NodeInterface(publishes=(
        Endpoint("(the bag's topics)", '(each its recorded type)',
                 'with the QoS they were recorded with'),
        Endpoint(CLOCK, CLOCK_TYPE, 'with --clock'))),
    SHADOW_NODE: NodeInterface(
        publishes=tuple(Endpoint(name, JOINT_STATE_TYPE, f'the predicted {joint} joint, at '
                                 'every sample taken') for joint, name in STATE_TOPICS.items())
        + (Endpoint(CASING_INNOVATION, JOINT_STATE_TYPE, 'joint casing, position: measured - '
                    'predicted Y [m], at every sample with a casing measurement'),
           Endpoint(DIAGNOSTICS, DIAGNOSTICS_TYPE, 'once a second and at once when the '
                    'level changes or the attribution is in')),
        subscribes=tuple(Endpoint(f'<machine_namespace>/{STATE_TOPICS[joint]}',
                                  JOINT_STATE_TYPE)
                         for joint in (conv.BASEPLATE, conv.ROTOR, conv.CASING))
        + (Endpoint(f'<machine_namespace>/{CLEARANCE_STATE}', ARRAY_TYPE,
                    'the clearances the machine reports [m]'),)),
}


def status_name(node_name: str, task: str) -> str:
    """Return the diagnostic status name of a node's task; node_name is fully qualified."""
    return f'{node_name}: {task}'


def hardware_id(namespace: str) -> str:
    """Return the hardware_id of the twin in a namespace ('/' or '/machine1')."""
    return HARDWARE + namespace.rstrip('/')


def is_twin_topic(name: str, namespace: str) -> bool:
    """Whether a fully qualified topic is the twin's of `namespace` ('/' or '/machine1').

    It is if it lies in that namespace, or is /diagnostics or /clock: in the root namespace
    every topic, in another one its own and the two absolute ones, so that another twin's
    topics are left to that twin's recorder and relay.
    """
    return (namespace == '/' or name.startswith(namespace.rstrip('/') + '/')
            or name in (DIAGNOSTICS, CLOCK))


def absolute_namespace(namespace: str) -> str:
    """Return a namespace made absolute ('machine1' -> '/machine1'), as rcl would take it.

    Raises ValueError with rclpy's reason for a namespace that ROS refuses.
    """
    absolute = namespace if namespace.startswith('/') else '/' + namespace
    try:
        validate_namespace(absolute)
    except InvalidNamespaceException as error:
        # rclpy's message spans three lines (the name and a caret under the fault).
        reason = str(error).splitlines()[0].removeprefix('Invalid namespace: ').rstrip(':')
        raise ValueError(f'{namespace!r} is not a ROS namespace: {reason}') from None
    return absolute


def scene_frame(namespace: str) -> str:
    """Return the frame_id of the scene's markers for a twin in `namespace` ('/' or '/m1')."""
    prefix = namespace.strip('/')
    return f'{prefix}/{SCENE_FRAME}' if prefix else SCENE_FRAME


def publisher_names(node: Node, topic: str) -> list[str]:
    """Return the fully qualified names of the nodes publishing `topic`, one per publisher.

    Sorted; a name twice is two nodes of that name (a second twin in the same namespace) or
    one node with two publishers. `topic` is fully qualified. The graph learns of a publisher
    a moment before it learns its node's name: such a one is UNNAMED_PUBLISHER.
    """
    return sorted(UNNAMED_PUBLISHER if info.node_name == RMW_UNKNOWN_NODE
                  else f'{info.node_namespace.rstrip("/")}/{info.node_name}'
                  for info in node.get_publishers_info_by_topic(topic))


def other_publisher_names(node: Node, topic: str) -> list[str]:
    """Return publisher_names of `topic` without the asking node's own publisher.

    One entry of the node's own name is taken out: another of that name is a second node of
    that name (a second twin in the same namespace).
    """
    names = publisher_names(node, topic)
    if node.get_fully_qualified_name() in names:
        names.remove(node.get_fully_qualified_name())
    return names


def is_status_of(name: str, namespace: str, task: str) -> bool:
    """Whether a status name is of `task` run by a node directly in `namespace`."""
    node, separator, status_task = name.partition(': ')
    prefix = namespace.rstrip('/') + '/'
    return (bool(separator) and status_task == task and node.startswith(prefix)
            and '/' not in node[len(prefix):])
