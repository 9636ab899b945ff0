"""The twin's topic names in one place, and the names its diagnostics go by.

Relative names follow the node's namespace, so that `__ns:=/machine1` moves a whole twin.
/diagnostics and /clock are absolute: diagnostic_aggregator, rqt_robot_monitor and every
use_sim_time node read them there whatever the namespace. Two twins then share /diagnostics,
and their statuses tell them apart by name: the node's fully qualified name and the task,
`/machine1/simulator: simulation`, with the hardware_id `rotor_impact_sim/machine1`.
"""

from . import ros_conversions as conv

STATE_TOPICS = {conv.CASING: 'casing/state', conv.IMPACT_BODY: 'impact_body/state',
                conv.ROTOR: 'rotor/state', conv.BASEPLATE: 'baseplate/state'}
JOINT_STATES = 'joint_states'  # all four joints in one message, when publish_joint_states
CLEARANCE_STATE = 'clearance/state'
CLEARANCE_COMMAND = 'clearance/command'
EXCITATION_ESTIMATE = '~/excitation_frequency'  # follows a renamed controller
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'
SIMULATION_TASK = 'simulation'  # the simulator's diagnostic task
CONTROL_TASK = 'control'  # the controller's
HARDWARE = 'rotor_impact_sim'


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


def is_status_of(name: str, namespace: str, task: str) -> bool:
    """Whether a status name is of `task` run by a node directly in `namespace`."""
    node, separator, status_task = name.partition(': ')
    prefix = namespace.rstrip('/') + '/'
    return (bool(separator) and status_task == task and node.startswith(prefix)
            and '/' not in node[len(prefix):])
