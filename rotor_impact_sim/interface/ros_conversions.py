"""Conversions between the model core's numbers and ROS messages, and command validation.

Nothing here integrates or decides policy; it only translates. Units are SI throughout:
s, m, m/s, rad, rad/s, N, N m.

Meaning of the JointState fields the simulator publishes (one joint per message):

=============  ===============  ===============  ==============================================
joint          position         velocity         effort
=============  ===============  ===============  ==============================================
casing         Y [m]            dY/dt [m/s]      contact force of the stops on the casing,
                                                 -(F_I1 + F_I2) [N]
impact_body    Y_t [m]          dY_t/dt [m/s]    contact force of the stops on the impact body,
                                                 F_I1 + F_I2 [N]
rotor          Phi [rad],       dPhi/dt [rad/s]  motor torque M_Z - k_M dPhi/dt [N m]
               not wrapped
baseplate      y_z [m]          dy_z/dt [m/s]    force the suspension transmits to the
                                                 baseplate, k_1 (Y - y_z) + b (dY - dy_z) [N]
=============  ===============  ===============  ==============================================

Positive is up (REP 103 z). Displacements are measured from static equilibrium unless the
simulator runs with gravity_reference 'absolute' (then from the unstretched springs).

QoS of the twin's topics: reliable_qos(depth) for states, commands, diagnostics and
casing/p2p, and latched_qos() for clearance/state and scene/markers (late joiners get the last
value).
"""

import math
from typing import Iterable, Mapping, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

CASING = 'casing'
IMPACT_BODY = 'impact_body'
ROTOR = 'rotor'
BASEPLATE = 'baseplate'
JOINT_NAMES = (CASING, IMPACT_BODY, ROTOR, BASEPLATE)

_NANOSECONDS_PER_SECOND = 1_000_000_000
ANSWERS_STAMP_LABEL = 'answers_state_stamp'  # see clearance_message


def seconds_from_stamp(stamp: Time) -> float:
    """Return the time of a builtin_interfaces/Time in seconds."""
    seconds: float = stamp.sec + stamp.nanosec * 1e-9
    return seconds


def clearance_message(upper: float, lower: float,
                      answers_stamp: Time | None = None) -> Float64MultiArray:
    """std_msgs/Float64MultiArray [c_1, c_2] in m, with a labelled layout.

    answers_stamp (a builtin_interfaces/Time, optional): the stamp of the state this command
    answers, carried as a second layout dimension labelled ANSWERS_STAMP_LABEL with size =
    sec and stride = nanosec. Readers of `data` are unaffected; the simulator uses it to
    measure the latency from a state to the command that answers it taking effect.
    """
    message = Float64MultiArray()
    message.layout.dim = [MultiArrayDimension(label='upper_lower_clearance', size=2, stride=2)]
    if answers_stamp is not None:
        message.layout.dim.append(MultiArrayDimension(
            label=ANSWERS_STAMP_LABEL, size=answers_stamp.sec, stride=answers_stamp.nanosec))
    message.data = [float(upper), float(lower)]
    return message


def answered_stamp_nanoseconds(message: Float64MultiArray) -> int | None:
    """Return the stamp [ns] of the state a clearance command answers, or None if untagged."""
    for dimension in message.layout.dim:
        if dimension.label == ANSWERS_STAMP_LABEL:
            stamp: int = dimension.size * _NANOSECONDS_PER_SECOND + dimension.stride
            return stamp
    return None


def joint_values(row: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """Return (position, velocity, effort) of each joint, in JOINT_NAMES order, of a tick.

    row: a tick's sample (simulation.TICK_COLUMNS) as a list; the table above says what each
    value is.
    """
    _, y, dy, y_t, dy_t, phi, dphi, upper, lower, y_z, dy_z, torque, suspension = row
    impact = upper + lower
    return ((y, dy, 0.0 - impact), (y_t, dy_t, impact), (phi, dphi, torque),
            (y_z, dy_z, suspension))


class ClearanceCommandError(ValueError):
    """A clearance command was refused; the message says why."""


def parse_clearance_command(values: Iterable[object], max_clearance: float
                            ) -> tuple[float, float]:
    """Return (c_1, c_2) [m] from a command's data: [c_1, c_2], or [c] for both stops.

    Raises ClearanceCommandError naming the problem when the command has the wrong length or a
    value is not finite, not positive, or above max_clearance [m].
    """
    try:
        numbers = [float(v) for v in values]  # type: ignore[arg-type]  # refused if no number
    except (TypeError, ValueError) as error:
        raise ClearanceCommandError(f'clearance command is not a list of numbers: {error}')
    if len(numbers) not in (1, 2):
        raise ClearanceCommandError(
            f'clearance command needs 1 value (both stops) or 2 values [c_1, c_2] in m, '
            f'got {len(numbers)}')
    for label, value in zip(('c_1', 'c_2') if len(numbers) == 2 else ('c',), numbers):
        if not math.isfinite(value):
            raise ClearanceCommandError(f'clearance {label} must be finite, got {value!r}')
        if value <= 0.0:
            raise ClearanceCommandError(f'clearance {label} must be > 0 m, got {value!r}')
        if value > max_clearance:
            raise ClearanceCommandError(
                f'clearance {label} = {value!r} m exceeds max_clearance = {max_clearance!r} m')
    if len(numbers) == 1:
        return numbers[0], numbers[0]
    return numbers[0], numbers[1]


def key_values(values: Mapping[str, object]) -> list[KeyValue]:
    """diagnostic_msgs/KeyValue list from a dict; floats in %.6g, the rest with str()."""
    pairs = []
    for key, value in values.items():
        if isinstance(value, float):
            text = f'{value:.6g}'
        else:
            text = str(value)
        pairs.append(KeyValue(key=key, value=text))
    return pairs


def reliable_qos(depth: int) -> QoSProfile:
    """Return the QoS of the twin's streams: reliable, volatile, the last depth kept."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos() -> QoSProfile:
    """Return the QoS of clearance/state and scene/markers: reliable, transient-local, depth 1."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
