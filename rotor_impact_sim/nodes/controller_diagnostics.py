"""What the controller node says of its control on /diagnostics: the activity, level and message.

No node here: the node gathers the values (the controller's status and its own counters) and
this module turns them into the DiagnosticArray it publishes once a second and at once when the
activity changes. Level OK while running, WARN while waiting, without estimate or holding,
ERROR in safe; at least WARN while the commands are not in force, ERROR while the states come
from several publishers. SI units, said in each key.
"""

from typing import Dict, List, Optional, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rotor_impact_sim.control.watchdog import HOLDING, PAUSED, RUNNING, SAFE, WAITING
from rotor_impact_sim.interface import ros_conversions as conv
from rotor_impact_sim.interface.codec import NANOSECONDS_PER_SECOND

ENDED = 'ended'  # the activity once the simulator has reported the end of its run

LEVELS = {RUNNING: DiagnosticStatus.OK, WAITING: DiagnosticStatus.WARN,
          'no_estimate': DiagnosticStatus.WARN, HOLDING: DiagnosticStatus.WARN,
          SAFE: DiagnosticStatus.ERROR, PAUSED: DiagnosticStatus.OK,
          ENDED: DiagnosticStatus.OK}


def reported_activity(watchdog_state: str, controller_activity: str,
                      simulation_ended: bool) -> str:
    """Return the activity to report: the watchdog's while the states are missing.

    Once the simulator has reported the end of its run, missing states are its end: ENDED.
    """
    if watchdog_state in (HOLDING, SAFE) and simulation_ended:
        return ENDED
    if watchdog_state in (WAITING, HOLDING, SAFE):
        return watchdog_state
    return controller_activity


def control_report(values: Dict[str, object], commands_in_force: bool,
                   several_sources: bool, name: str, hardware_id: str,
                   latest_time: Optional[float]) -> DiagnosticArray:
    """Return the DiagnosticArray of the status name with values (its 'mode' and 'activity').

    several_sources: whether a state topic has more than one publisher;
    latest_time [s]: the stamp of the latest state (simulated time, the twin's one time base),
    or None before the first.
    """
    current = str(values['activity'])
    status = DiagnosticStatus(name=name, hardware_id=hardware_id)
    status.level = LEVELS.get(current, DiagnosticStatus.WARN)
    status.message = f'{values["mode"]}: {current}'
    if not commands_in_force:
        status.level = max(status.level, DiagnosticStatus.WARN)
        status.message += ' (commands not in force: see clearance_mismatches)'
    if several_sources:
        status.level = DiagnosticStatus.ERROR
        status.message += ' (states from several publishers: see state_sources)'
    status.values = conv.key_values(values)
    report = DiagnosticArray(status=[status])
    latest = round((latest_time or 0.0) * NANOSECONDS_PER_SECOND)
    report.header.stamp = Time(sec=latest // NANOSECONDS_PER_SECOND,
                               nanosec=latest % NANOSECONDS_PER_SECOND)
    return report


def sources_change(before: Dict[str, List[str]],
                   now: Dict[str, List[str]]) -> Tuple[List[str], Optional[str]]:
    """Return (warnings, info) to log for the state topics with several publishers.

    before, now: {topic: its publishers} of the topics with more than one, a second ago and
    now. A warning for each topic that has gained publishers (or other ones); info once all
    have one publisher again, else None.
    """
    warnings = [f'{topic} has {len(names)} publishers ({", ".join(names)}): the states of two '
                'sources are mixed, and the estimate and the commands follow neither; give '
                'each twin a namespace of its own, and replay a bag only where no simulator '
                'publishes' for topic, names in now.items() if before.get(topic) != names]
    back_to_one = 'the states have one publisher again' if before and not now else None
    return warnings, back_to_one
