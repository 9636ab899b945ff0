"""The twin's messages as CDR bytes, without rclpy: encoded once per tick, decoded at offsets.

The simulator publishes serialized messages and the controller, the recorder and the analysis
tools read them serialized, because building or parsing a Python message object costs more
than everything else a tick does. ROS 2 middlewares carry plain CDR (XCDR1): a 4-byte
encapsulation header (0x0001 little endian, 0x0000 big endian), then the fields, each aligned
to its own size counted from the end of that header.

A sensor_msgs/JointState with one joint whose name is known has a fixed layout: only the
stamp and the three numbers change. `OneJointState` writes it with one struct call and reads
it at those offsets, falling back to `decode_joint_state` (any JointState, either byte order)
for anything else.
"""

import struct
from typing import Optional, Tuple

NANOSECONDS_PER_SECOND = 1_000_000_000
LITTLE_ENDIAN_CDR = b'\x00\x01\x00\x00'
_ENCAPSULATIONS = {0x0000: False, 0x0001: True}  # identifier -> little endian?
_HEADER = 4  # bytes of the encapsulation header


class CdrError(ValueError):
    """Bytes that are not a CDR-encoded message of the expected type."""


def split_stamp(stamp_ns: int) -> Tuple[int, int]:
    """(sec, nanosec) of a time in nanoseconds (builtin_interfaces/Time's fields)."""
    return divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)


class _Writer:
    """Appends CDR fields (little endian) with their alignment; remembers every field."""

    def __init__(self):
        self.data = bytearray(LITTLE_ENDIAN_CDR)
        self.fields = []  # (offset, struct code, value) of each field written

    def align(self, size):
        self.data += b'\0' * (-(len(self.data) - _HEADER) % size)

    def put(self, code, value):
        self.align(1 if code.endswith('s') else struct.calcsize('<' + code))
        self.fields.append((len(self.data), code, value))
        self.data += struct.pack('<' + code, value)
        return len(self.fields) - 1

    def string(self, text):
        encoded = text.encode('utf-8') + b'\0'
        self.put('I', len(encoded))
        self.put(f'{len(encoded)}s', encoded)

    def doubles(self, values):
        """Write a sequence<float64>; return its first element's field index (None if empty)."""
        self.put('I', len(values))
        indices = [self.put('d', value) for value in values]
        return indices[0] if indices else None


def encode_joint_state(stamp_ns: int, names, position, velocity, effort,
                       frame_id: str = '') -> bytes:
    """Serialize a sensor_msgs/JointState (little-endian CDR)."""
    return bytes(_joint_state_writer(stamp_ns, names, position, velocity, effort,
                                     frame_id)[0].data)


def _joint_state_writer(stamp_ns, names, position, velocity, effort, frame_id):
    writer = _Writer()
    sec, nanosec = split_stamp(stamp_ns)
    stamp = writer.put('i', sec)
    writer.put('I', nanosec)
    writer.string(frame_id)
    writer.put('I', len(names))
    for name in names:
        writer.string(name)
    firsts = [writer.doubles(list(values)) for values in (position, velocity, effort)]
    return writer, [stamp] + firsts


def header_stamp(data) -> int:
    """Return the stamp [ns] of a serialized message that begins with a std_msgs/Header.

    Raises CdrError for bytes too short for it or in an encapsulation this codec does not read.
    """
    if len(data) < _HEADER + 8:
        raise CdrError('message too short for a header stamp')
    little = _ENCAPSULATIONS.get((data[0] << 8) | data[1])
    if little is None:
        raise CdrError(f'unsupported CDR encapsulation 0x{data[0]:02x}{data[1]:02x}')
    sec, nanosec = struct.unpack_from('<iI' if little else '>iI', data, _HEADER)
    return sec * NANOSECONDS_PER_SECOND + nanosec


def decode_joint_state(data) -> tuple:
    """(stamp_ns, frame_id, names, position, velocity, effort) of a serialized JointState.

    position, velocity and effort are tuples of floats (empty for an empty field). Raises
    CdrError for bytes that are not a plain-CDR JointState.
    """
    size = len(data)
    if size < _HEADER:
        raise CdrError('message shorter than its encapsulation header')
    little = _ENCAPSULATIONS.get((data[0] << 8) | data[1])
    if little is None:
        raise CdrError(f'unsupported CDR encapsulation 0x{data[0]:02x}{data[1]:02x}')
    order = '<' if little else '>'
    u32 = struct.Struct(order + 'I').unpack_from
    try:
        sec, nanosec = struct.unpack_from(order + 'iI', data, _HEADER)
        position = _HEADER + 8

        def text():
            nonlocal position
            position += -(position - _HEADER) % 4
            length = u32(data, position)[0]
            if length == 0 or position + 4 + length > size:
                raise CdrError('bad string length')
            value = bytes(data[position + 4:position + 3 + length]).decode('utf-8', 'replace')
            position += 4 + length
            return value

        frame_id = text()
        position += -(position - _HEADER) % 4
        count = u32(data, position)[0]
        position += 4
        if count > size:
            raise CdrError('bad name count')
        names = tuple(text() for _ in range(count))
        fields = []
        for _ in range(3):
            position += -(position - _HEADER) % 4
            count = u32(data, position)[0]
            position += 4
            if count:
                position += -(position - _HEADER) % 8
                if position + 8 * count > size:
                    raise CdrError('sequence runs past the message')
                fields.append(struct.unpack_from(f'{order}{count}d', data, position))
                position += 8 * count
            else:
                fields.append(())
    except struct.error as error:
        raise CdrError(f'message ends early ({error})') from None
    return (sec * NANOSECONDS_PER_SECOND + nanosec, frame_id, names, fields[0], fields[1],
            fields[2])


class OneJointState:
    """A one-joint JointState of a fixed name, written with one struct call, read at offsets.

    encode(stamp_ns, position, velocity, effort) -> bytes; decode(data) -> (stamp_ns, position,
    velocity, effort), where velocity and effort are None if the message leaves them empty.
    """

    def __init__(self, name: str):
        self.name = name
        writer, variable = _joint_state_writer(0, [name], [0.0], [0.0], [0.0], '')
        self.size = len(writer.data)
        # One struct over the whole message: every field at its offset, padding skipped
        # (other writers leave arbitrary bytes there).
        layout, end = ['<'], 0
        for offset, code, _ in writer.fields:
            layout.append(f'{offset - end}x{code}' if offset > end else code)
            end = offset + struct.calcsize('<' + code)
        self._struct = struct.Struct(''.join(layout))
        self._variable = variable  # field indices of sec, position, velocity, effort
        template = [value for _, _, value in writer.fields]
        # The constant fields, as runs between the variable ones (nanosec follows sec).
        sec, position, velocity, effort = variable
        self._runs = [(sec + 2, position), (position + 1, velocity), (velocity + 1, effort)]
        self._constants = [tuple(template[a:b]) for a, b in self._runs]
        self._template = template

    def encode(self, stamp_ns: int, position: float, velocity: float, effort: float) -> bytes:
        """Return the serialized message (little-endian CDR, zero padding)."""
        values = self._template
        sec_index, position_index, velocity_index, effort_index = self._variable
        values[sec_index], values[sec_index + 1] = divmod(stamp_ns, NANOSECONDS_PER_SECOND)
        values[position_index] = position
        values[velocity_index] = velocity
        values[effort_index] = effort + 0.0  # -0.0 (a force that vanished) reads as 0.0
        return LITTLE_ENDIAN_CDR + self._struct.pack(*values)[_HEADER:]

    def decode(self, data) -> Tuple[int, float, Optional[float], Optional[float]]:
        """(stamp_ns, position, velocity, effort) of a serialized JointState's first joint.

        Messages in this joint's own layout are read at fixed offsets; any other JointState
        goes through decode_joint_state. Raises CdrError if there is no position.
        """
        if len(data) == self.size and data[:2] == LITTLE_ENDIAN_CDR[:2]:
            values = self._struct.unpack_from(data)
            if all(values[a:b] == constant
                   for (a, b), constant in zip(self._runs, self._constants)):
                sec, position, velocity, effort = (values[i] for i in self._variable)
                return (sec * NANOSECONDS_PER_SECOND + values[self._variable[0] + 1],
                        position, velocity, effort)
        stamp, _, _, position, velocity, effort = decode_joint_state(data)
        if not position:
            raise CdrError('JointState without a position')
        return (stamp, position[0], velocity[0] if velocity else None,
                effort[0] if effort else None)


def decode_float64_multi_array(data) -> tuple:
    """Return the data of a serialized std_msgs/Float64MultiArray as a tuple of floats.

    The layout (dimension labels, sizes, strides) is skipped. Raises CdrError for bytes that
    are not a plain-CDR Float64MultiArray.
    """
    size = len(data)
    if size < _HEADER:
        raise CdrError('message shorter than its encapsulation header')
    little = _ENCAPSULATIONS.get((data[0] << 8) | data[1])
    if little is None:
        raise CdrError(f'unsupported CDR encapsulation 0x{data[0]:02x}{data[1]:02x}')
    order = '<' if little else '>'
    u32 = struct.Struct(order + 'I').unpack_from
    position = _HEADER

    def number():
        nonlocal position
        position += -(position - _HEADER) % 4
        value = u32(data, position)[0]
        position += 4
        return value

    try:
        dimensions = number()
        if dimensions > size:
            raise CdrError('bad dimension count')
        for _ in range(dimensions):
            length = number()
            if length == 0 or position + length > size:
                raise CdrError('bad string length')
            position += length
            number()
            number()
        number()  # data_offset
        count = number()
        if count:
            position += -(position - _HEADER) % 8
        if position + 8 * count > size:
            raise CdrError('sequence runs past the message')
        return struct.unpack_from(f'{order}{count}d', data, position)
    except struct.error as error:
        raise CdrError(f'message ends early ({error})') from None


def encode_clock(stamp_ns: int) -> bytes:
    """Serialize a rosgraph_msgs/Clock (builtin_interfaces/Time clock)."""
    return LITTLE_ENDIAN_CDR + struct.pack('<iI', *split_stamp(stamp_ns))
