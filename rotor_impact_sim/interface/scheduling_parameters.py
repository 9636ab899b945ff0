"""The real-time scheduling parameters of the simulator, the controller and the recorder.

One spec for the three nodes: realtime_priority, lock_memory and cpu_affinity, read-only (a
process is scheduled once, when its node has started). The default priorities are ordered by
what must not be late: the simulator's tick first, then the controller, which answers each
state, then the recorder, which drains the middleware before its queues fill and can take a
late message at no loss. core.scheduling applies them.
"""

from typing import Any, Dict, Optional, Tuple

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from rotor_impact_sim.core import scheduling
from rotor_impact_sim.core.scheduling import HIGHEST_PRIORITY, SchedulingInForce, SchedulingRequest

# SCHED_FIFO priorities by default (ros2_control's controller_manager takes 50)
DEFAULT_PRIORITIES = {'simulator': 50, 'controller': 45, 'recorder': 40}
# The twin's --realtime-priority N: the simulator at N, each next node this much lower
TWIN_PRIORITY_STEP = 5
PARAMETER_NAMES = ('realtime_priority', 'lock_memory', 'cpu_affinity')


def descriptors(default_priority: int
                ) -> Dict[str, Tuple[int | bool | None, ParameterDescriptor]]:
    """{name: (default, descriptor)} of the scheduling parameters of a node."""
    return {
        'realtime_priority': (default_priority, ParameterDescriptor(
            name='realtime_priority', type=ParameterType.PARAMETER_INTEGER, read_only=True,
            description=('SCHED_FIFO priority of every thread of the process, where the '
                         'system permits it (else ordinary scheduling, with a warning that '
                         'says how to permit it); 0 = ordinary scheduling with a short time '
                         'slice; a real-time policy set from outside (chrt) is kept'),
            integer_range=[IntegerRange(from_value=0, to_value=HIGHEST_PRIORITY, step=1)])),
        'lock_memory': (True, ParameterDescriptor(
            name='lock_memory', type=ParameterType.PARAMETER_BOOL, read_only=True,
            description=('lock the process memory (mlockall) while it runs real-time, so '
                         'that no page it touched is paged out'))),
        'cpu_affinity': (None, ParameterDescriptor(
            name='cpu_affinity', type=ParameterType.PARAMETER_INTEGER_ARRAY, read_only=True,
            description='cores the process may run on (e.g. [1]); empty = any')),
    }


def declare_scheduling_parameters(node: Node, default_priority: int) -> SchedulingRequest:
    """Declare the three parameters on node; the request they make (SchedulingError)."""
    values: Dict[str, Any] = {}
    for name, (default, descriptor) in descriptors(default_priority).items():
        if default is None:
            node.declare_parameter(name, Parameter.Type.INTEGER_ARRAY, descriptor)
            try:
                values[name] = tuple(node.get_parameter(name).value)
            except ParameterUninitializedException:
                values[name] = ()
        else:
            node.declare_parameter(name, default, descriptor)
            values[name] = node.get_parameter(name).value
    return SchedulingRequest(values['realtime_priority'], values['lock_memory'],
                             values['cpu_affinity'])


def schedule_process(node: Node) -> Optional[SchedulingInForce]:
    """Schedule the process as node.scheduling_request says, if it has one; log the outcome.

    node.on_scheduled(in_force), where the node has it, hears what is in force (for its
    diagnostics). Nodes without a scheduling_request are left as they are.
    """
    request = getattr(node, 'scheduling_request', None)
    if request is None:
        return None
    in_force = scheduling.apply(request)
    logger = node.get_logger()
    for level, text in in_force.notes:
        # One call site per severity: rclpy refuses a call site whose severity changes.
        if level == 'warning':
            logger.warning(f'scheduling: {text}')
        else:
            logger.info(f'scheduling: {text}')
    on_scheduled = getattr(node, 'on_scheduled', None)
    if on_scheduled is not None:
        on_scheduled(in_force)
    return in_force


def twin_priorities(simulator_priority: int) -> Dict[str, int]:
    """{node: realtime_priority} for a twin whose simulator runs at simulator_priority.

    The order of DEFAULT_PRIORITIES is kept, TWIN_PRIORITY_STEP apart, never below 1; 0 is
    ordinary scheduling for every node.
    """
    if simulator_priority == 0:
        return dict.fromkeys(DEFAULT_PRIORITIES, 0)
    return {name: max(1, simulator_priority - index * TWIN_PRIORITY_STEP)
            for index, name in enumerate(DEFAULT_PRIORITIES)}
