"""What `rotor-impact-twin` watches while it runs: the simulator's reports and the namespace.

TwinMonitor, the twin's one ROS node, listens to the simulator's 1-Hz diagnostics and
clearance/state (none of the 1-kHz states), condenses them into the summary line and the final
totals, and resumes a simulator that waits for the recorder. SummaryLines prints those lines
without repeats; NamespaceWatch decides when other publishers of the namespace's casing/state
end the twin or are told of.
"""

import math
import sys
import time
from typing import Callable, Optional, TextIO

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rotor_impact_sim.core.realtime import PAUSED
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.nodes import simulator as simulator_node
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

RECORDER_NODE = topics.RECORDER_NODE
P2P_WINDOW = simulator_node.DIAGNOSTICS_PERIOD  # s of wall clock each casing_p2p_m covers
HOLD_REPEAT = 1.0  # s between repeated resume requests to a simulator still waiting
# s from the start in which another publisher of the namespace's casing/state ends the twin:
# its own simulator's node is in the graph by then (it is made before the model is loaded).
NAMESPACE_CHECK = 20.0
# s a second publisher of casing/state may stay unnamed before the twin speaks of it: the graph
# learns a node's name a moment after its endpoints, and later still on a busy machine.
NAME_WAIT = 3.0


class TwinMonitor(Node):
    """Condenses the simulator's diagnostics and clearance/state into a summary line."""

    def __init__(self, namespace: str = ''):
        super().__init__('twin_monitor', namespace=namespace or '')
        self.create_subscription(Float64MultiArray, topics.CLEARANCE_STATE,
                                 self._on_clearance, conv.latched_qos())
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)
        self._namespace = (namespace or '').rstrip('/')
        self._pause_client = self.create_client(
            SetBool, f'{self._namespace}/{simulator_node.NODE_NAME}/pause')
        self._resumed_at = None  # monotonic time of the first resume request
        self._asked_at = None  # and of the latest
        # Publisher GID of each simulator status heard -> (first heard, only 'paused' so far).
        self._reporters = {}
        self.clearances = None
        self.diagnostics = {}  # key -> value (text) of the simulator's latest status
        self.controller_diagnostics = {}  # and of the controller's
        self.simulator_waiting = False  # a simulator of the namespace has reported 'paused'

    def state_publishers(self) -> list:
        """Return the nodes publishing the namespace's casing/state (one per publisher)."""
        return topics.publisher_names(
            self, f'{self._namespace}/{topics.STATE_TOPICS[conv.CASING]}')

    def recorder_subscribed(self) -> bool:
        """Return True once the recorder subscribes to every state topic of the simulator."""
        for topic in topics.STATE_TOPICS.values():
            readers = self.get_subscriptions_info_by_topic(f'{self._namespace}/{topic}')
            if not any(info.node_name == RECORDER_NODE for info in readers):
                return False
        return True

    def resume_simulator(self) -> bool:
        """Ask the (paused) simulator to run; return True once the request is sent."""
        if self._resumed_at is not None:
            return True
        if not self._pause_client.service_is_ready():
            return False
        self._pause_client.call_async(SetBool.Request(data=False))
        self._resumed_at = self._asked_at = time.monotonic()
        return True

    def resume_latecomer(self) -> None:
        """Ask again, once a second, while a simulator first heard after the resume waits.

        A request reaches the simulators in the graph when it is sent: one sent on another
        twin's simulator's report of waiting, before this twin's own was in the graph, left
        this one paused while the other twin ended.
        """
        now = time.monotonic()
        if (self._resumed_at is None or now - self._asked_at < HOLD_REPEAT
                or not self._pause_client.service_is_ready()):
            return
        if any(paused_only and heard > self._resumed_at
               for heard, paused_only in self._reporters.values()):
            self._pause_client.call_async(SetBool.Request(data=False))
            self._asked_at = now

    def _on_clearance(self, message):
        if len(message.data) == 2:
            self.clearances = (message.data[0], message.data[1])

    def _on_diagnostics(self, message, info):
        for status in message.status:
            if topics.is_status_of(status.name, self._namespace or '/', topics.CONTROL_TASK):
                self.controller_diagnostics = {kv.key: kv.value for kv in status.values}
            if topics.is_status_of(status.name, self._namespace or '/',
                                   topics.SIMULATION_TASK):
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostics['message'] = status.message
                paused = self.diagnostics.get('state') == PAUSED
                self.simulator_waiting |= paused
                publisher = info.get('publisher_gid')
                key = bytes(publisher['data']) if publisher else None
                heard, paused_only = self._reporters.get(key, (time.monotonic(), True))
                self._reporters[key] = (heard, paused_only and paused)

    def summary(self) -> str:
        """One line: sim time, achieved RTF, casing p2p, impacts/s, clearances."""
        parts = []
        values = self.diagnostics
        if values:
            parts.append(f't = {_number(values.get("sim_time_s"), "{:7.2f}")} s')
            parts.append(f'RTF {_number(values.get("real_time_factor_achieved"), "{:.2f}")}')
            parts.append(f'casing p2p {_number(values.get("casing_p2p_m"), "{:.3f}", 1e3)} mm '
                         f'(last {P2P_WINDOW:g} s)')
            parts.append(f'impacts {_number(values.get("impacts_per_second"), "{:.1f}")}/s')
            skipped = _share(values.get('overruns'), values.get('published_ticks'))
            parts.append(f'ticks skipped {skipped}')
        else:
            parts.append(f'no diagnostics from the simulator on {topics.DIAGNOSTICS}')
        if self.clearances is not None:
            parts.append(f'c_1 {self.clearances[0] * 1e3:.2f} mm, '
                         f'c_2 {self.clearances[1] * 1e3:.2f} mm')
        state = values.get('state')
        if state and state not in ('running', 'finished'):
            parts.append(f'{state}: {values.get("message", "")}')
        return ' | '.join(parts)

    def final_lines(self) -> list:
        """Return the run's totals: the ticks skipped, and how each node was scheduled."""
        lines = []
        values = self.diagnostics
        if 'overruns_total' in values:
            published, skipped = values['published_ticks_total'], values['overruns_total']
            lines.append(f'[twin] ticks: {published} published, {skipped} skipped '
                         f'({_share(skipped, published)}); command latency p99 '
                         f'{_number(values.get("command_latency_p99_total_s"), "{:.2f}", 1e3)}'
                         ' ms')
        scheduled = [f'{name} {_scheduling(found)}' for name, found in
                     (('simulator', values), ('controller', self.controller_diagnostics))
                     if 'scheduling_policy' in found]
        if scheduled:
            lines.append('[twin] scheduling: ' + '; '.join(scheduled))
        return lines


def _share(part, published):
    """'0.2 %': part of part + published (diagnostics texts); '-' if not numbers."""
    try:
        part, total = float(part), float(part) + float(published)
    except (TypeError, ValueError):
        return '-'
    return f'{100.0 * part / total:.1f} %' if total > 0 else '-'


def _scheduling(values: dict) -> str:
    """'SCHED_FIFO 50, memory locked' from a node's diagnostics."""
    policy = values.get('scheduling_policy', '?')
    text = policy if policy == 'SCHED_OTHER' else f'{policy} {values.get("realtime_priority")}'
    if values.get('scheduling_origin') == 'outside':
        text += ' (set from outside)'
    elif values.get('scheduling_origin') == 'refused':
        text += ' (real-time not permitted)'
    text += ', memory locked' if values.get('memory_locked') == 'True' else ''
    return text


class SummaryLines:
    """Prints the summary lines, leaving out one that repeats the line before it.

    The end of a run would otherwise show its last line up to three times: the simulator's
    final report in the loop, again before the twin notices that the simulator has ended,
    and once more after the nodes are stopped.
    """

    def __init__(self, stream: TextIO = sys.stdout):
        self._stream = stream
        self._last = None

    def show(self, line: str) -> None:
        """Print line unless it is the line printed last."""
        if line != self._last:
            print(line, file=self._stream, flush=True)
            self._last = line


class NamespaceWatch:
    """Decides when other publishers of the namespace's casing/state end the twin or are told of.

    Another publisher seen while the twin holds its simulator, or in its first NAMESPACE_CHECK
    s, ends it (REFUSE); one seen later is told of once per set of publishers (WARN). Either
    waits up to NAME_WAIT s for the graph to name the nodes, so that the message names them.
    """

    REFUSE = 'refuse'
    WARN = 'warn'

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._check_until = clock() + NAMESPACE_CHECK
        self._crowded_since = None  # clock time since which others publish too
        self._refuse = False  # whether that began while others end the twin
        self._told = []  # the publishers last warned of

    def checking(self) -> bool:
        """Whether the twin is still in its first NAMESPACE_CHECK s."""
        return self._clock() < self._check_until

    def look(self, publishers: list, holding: bool) -> Optional[str]:
        """Return REFUSE, WARN or None for the publishers of casing/state seen now.

        `holding`: the twin holds its simulator for the recorder.
        """
        now = self._clock()
        if len(publishers) < 2:
            self._crowded_since = None
            self._told = []
            return None
        if self._crowded_since is None:
            self._crowded_since = now
            self._refuse = holding or now < self._check_until
        if topics.UNNAMED_PUBLISHER in publishers and now < self._crowded_since + NAME_WAIT:
            return None
        if self._refuse:
            return self.REFUSE
        if publishers == self._told:
            return None
        self._told = list(publishers)
        return self.WARN


def _number(text, style, scale=1.0):
    """Format a diagnostics value (text) times scale; '-' if missing or not a finite number."""
    try:
        value = float(text) * scale
    except (TypeError, ValueError):
        return '-'
    return style.format(value) if math.isfinite(value) else '-'
