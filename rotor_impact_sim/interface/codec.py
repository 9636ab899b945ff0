"""The twin's messages as CDR bytes, without rclpy: encoded once per tick, decoded at offsets.

The simulator publishes serialized messages and the controller, the recorder and the analysis
tools read them serialized, because building or parsing a Python message object costs more
than everything else a tick does. ROS 2 middlewares carry plain CDR (XCDR1): a 4-byte
encapsulation header (0x0001 little endian, 0x0000 big endian), then the fields, each aligned
to its own size counted from the end of that header.

A sensor_msgs/JointState whose joint names are known has a fixed layout: only the stamp and
the numbers change. `OneJointState` writes a one-joint state with one struct call and reads it
at those offsets, falling back to `decode_joint_state` (any JointState, either byte order) for
anything else; `JointStates` writes the several joints of a mechanism the same way.

A visualization_msgs/MarkerArray is written by `encode_marker_array` from `Marker` values and
read back by `decode_marker_array`; the texture, UV coordinates and mesh fields, which the
twin's scene does not use, are written empty and skipped when read.
"""

from dataclasses import dataclass
import functools
import struct
from typing import Any, cast, Iterable, Optional, Sequence, Tuple, Union

# What a serialized message is handed over as.
Serialized = Union[bytes, bytearray, memoryview]
# A decoded sensor_msgs/JointState: stamp [ns], frame_id, names, position, velocity, effort.
JointStateFields = Tuple[int, str, Tuple[str, ...], Tuple[float, ...], Tuple[float, ...],
                         Tuple[float, ...]]

NANOSECONDS_PER_SECOND = 1_000_000_000
LITTLE_ENDIAN_CDR = b'\x00\x01\x00\x00'
_ENCAPSULATIONS = {0x0000: False, 0x0001: True}  # identifier -> little endian?
_HEADER = 4  # bytes of the encapsulation header


class CdrError(ValueError):
    """Bytes that are not a CDR-encoded message of the expected type."""


def _byte_order(data: Serialized, minimum: int = _HEADER,
                short: str = 'message shorter than its encapsulation header') -> str:
    """Return the struct byte order ('<' or '>') of serialized CDR, or raise CdrError.

    minimum: the fewest bytes the caller can read (`short` says what they are missing).
    """
    if len(data) < minimum:
        raise CdrError(short)
    little = _ENCAPSULATIONS.get((data[0] << 8) | data[1])
    if little is None:
        raise CdrError(f'unsupported CDR encapsulation 0x{data[0]:02x}{data[1]:02x}')
    return '<' if little else '>'


def split_stamp(stamp_ns: int) -> Tuple[int, int]:
    """(sec, nanosec) of a time in nanoseconds (builtin_interfaces/Time's fields)."""
    return divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)


class _Writer:
    """Appends CDR fields (little endian) with their alignment; remembers every field."""

    def __init__(self) -> None:
        self.data = bytearray(LITTLE_ENDIAN_CDR)
        # (offset, struct code, value) of each field written
        self.fields: list[tuple[int, str, Any]] = []

    def align(self, size: int) -> None:
        self.data += b'\0' * (-(len(self.data) - _HEADER) % size)

    def put(self, code: str, value: Any) -> int:
        self.align(1 if code.endswith('s') else struct.calcsize('<' + code))
        self.fields.append((len(self.data), code, value))
        self.data += struct.pack('<' + code, value)
        return len(self.fields) - 1

    def string(self, text: str) -> None:
        encoded = text.encode('utf-8') + b'\0'
        self.put('I', len(encoded))
        self.put(f'{len(encoded)}s', encoded)

    def doubles(self, values: Sequence[float]) -> int:
        """Write a sequence<float64>; return the field index its first element has.

        An empty sequence returns the index a first element would have had, so that
        fields[first:first + len(values)] is the sequence either way.
        """
        self.put('I', len(values))
        first = len(self.fields)
        for value in values:
            self.put('d', value)
        return first


def encode_joint_state(stamp_ns: int, names: Sequence[str], position: Iterable[float],
                       velocity: Iterable[float], effort: Iterable[float],
                       frame_id: str = '') -> bytes:
    """Serialize a sensor_msgs/JointState (little-endian CDR)."""
    return bytes(_joint_state_writer(stamp_ns, names, position, velocity, effort,
                                     frame_id)[0].data)


def _joint_state_writer(stamp_ns: int, names: Sequence[str], position: Iterable[float],
                        velocity: Iterable[float], effort: Iterable[float], frame_id: str
                        ) -> tuple[_Writer, list[int]]:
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


def header_stamp(data: Serialized) -> int:
    """Return the stamp [ns] of a serialized message that begins with a std_msgs/Header.

    Raises CdrError for bytes too short for it or in an encapsulation this codec does not read.
    """
    order = _byte_order(data, _HEADER + 8, 'message too short for a header stamp')
    sec, nanosec = struct.unpack_from(order + 'iI', data, _HEADER)
    return cast(int, sec * NANOSECONDS_PER_SECOND + nanosec)


def decode_joint_state(data: Serialized) -> JointStateFields:
    """(stamp_ns, frame_id, names, position, velocity, effort) of a serialized JointState.

    position, velocity and effort are tuples of floats (empty for an empty field). Raises
    CdrError for bytes that are not a plain-CDR JointState.
    """
    reader = _Reader(data)
    stamp = reader.stamp()
    frame_id = reader.string()
    names = tuple(reader.string() for _ in range(reader.count(5)))  # 4 + at least 1 each
    position, velocity, effort = (reader.doubles() for _ in range(3))
    return stamp, frame_id, names, position, velocity, effort


def _whole_message_struct(writer: _Writer) -> struct.Struct:
    """Return one struct over a written message: every field at its offset.

    Padding is skipped: other writers leave arbitrary bytes there.
    """
    layout, end = ['<'], 0
    for offset, code, _ in writer.fields:
        layout.append(f'{offset - end}x{code}' if offset > end else code)
        end = offset + struct.calcsize('<' + code)
    return struct.Struct(''.join(layout))


class JointStates:
    """A JointState of fixed joint names (a whole mechanism), written with one struct call.

    encode(stamp_ns, positions, velocities, efforts) -> bytes, one value per name each.
    """

    def __init__(self, names: Iterable[str]) -> None:
        self.names = tuple(names)
        zeros = [0.0] * len(self.names)
        writer, variable = _joint_state_writer(0, self.names, zeros, zeros, zeros, '')
        self._struct = _whole_message_struct(writer)
        self._template = [value for _, _, value in writer.fields]
        self._sec, *firsts = variable
        self._slices = [slice(first, first + len(self.names)) for first in firsts]

    def encode(self, stamp_ns: int, positions: Sequence[float], velocities: Sequence[float],
               efforts: Iterable[float]) -> bytes:
        """Return the serialized message (little-endian CDR, zero padding)."""
        values = self._template
        values[self._sec], values[self._sec + 1] = divmod(stamp_ns, NANOSECONDS_PER_SECOND)
        position, velocity, effort = self._slices
        values[position] = positions
        values[velocity] = velocities
        values[effort] = [value + 0.0 for value in efforts]  # -0.0 reads as 0.0
        return LITTLE_ENDIAN_CDR + self._struct.pack(*values)[_HEADER:]


class OneJointState:
    """A one-joint JointState of a fixed name, written with one struct call, read at offsets.

    encode(stamp_ns, position, velocity, effort) -> bytes; decode(data) -> (stamp_ns, position,
    velocity, effort), where velocity and effort are None if the message leaves them empty.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        writer, variable = _joint_state_writer(0, [name], [0.0], [0.0], [0.0], '')
        self.size = len(writer.data)
        self._struct = _whole_message_struct(writer)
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

    def decode(self, data: Serialized) -> Tuple[int, float, Optional[float], Optional[float]]:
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


def decode_float64_multi_array(data: Serialized) -> Tuple[float, ...]:
    """Return the data of a serialized std_msgs/Float64MultiArray as a tuple of floats.

    The layout (dimension labels, sizes, strides) is skipped. Raises CdrError for bytes that
    are not a plain-CDR Float64MultiArray.
    """
    reader = _Reader(data)
    for _ in range(reader.count(12)):  # label (4 + at least 1), size, stride
        reader.string()
        reader.take('II', 4)
    reader.take('I', 4)  # data_offset
    return reader.doubles()


def encode_clock(stamp_ns: int) -> bytes:
    """Serialize a rosgraph_msgs/Clock (builtin_interfaces/Time clock)."""
    return LITTLE_ENDIAN_CDR + struct.pack('<iI', *split_stamp(stamp_ns))


Vector3 = Tuple[float, float, float]
ColorRGBA = Tuple[float, float, float, float]  # red, green, blue, alpha in [0, 1]

IDENTITY = (0.0, 0.0, 0.0, 1.0)  # the quaternion (x, y, z, w) of no rotation


@dataclass(frozen=True)
class Marker:
    """The fields of a visualization_msgs/Marker that the twin's scene uses.

    marker_type and action are the message's constants (CUBE = 1, ADD = 0, ...); position [m] and
    orientation (a quaternion x, y, z, w) are the pose in frame_id; scale is the marker's
    size [m] as the message defines it for its type; points [m] for the line and list types;
    colors are float32 on the wire; lifetime_ns 0 keeps the marker until it is replaced.
    """

    ns: str
    marker_id: int  # the message's id
    marker_type: int  # and its type
    position: Vector3
    scale: Vector3
    color: ColorRGBA
    stamp_ns: int = 0
    frame_id: str = ''
    action: int = 0
    orientation: Tuple[float, float, float, float] = IDENTITY
    lifetime_ns: int = 0
    frame_locked: bool = False
    points: Tuple[Vector3, ...] = ()
    text: str = ''


class _Layout:
    """Builds the struct format of CDR fields (little endian), aligned as it goes."""

    def __init__(self) -> None:
        self.codes = ['<']
        self.position = 0  # bytes after the encapsulation header

    def put(self, code: str, size: int) -> None:
        padding = -self.position % size
        if padding:
            self.codes.append(f'{padding}x')
        self.codes.append(code)
        self.position += padding + struct.calcsize('<' + code)

    def string(self, length: int) -> None:
        """Add a string of `length` bytes, its terminating NUL included."""
        self.put('I', 4)
        self.put(f'{length}s', 1)


@functools.lru_cache(maxsize=64)
def _marker_array_struct(shape: Tuple[Tuple[int, int, int, int], ...]) -> struct.Struct:
    """Return the layout of a MarkerArray of markers of this shape.

    shape: per marker, the byte lengths (NUL included) of frame_id and ns, the point count
    and the byte length of text. _marker_values gives the values in the same order.
    """
    layout = _Layout()
    layout.put('I', 4)
    for frame_id, ns, points, text in shape:
        layout.put('iI', 4)  # header: stamp, frame_id
        layout.string(frame_id)
        layout.string(ns)
        layout.put('iii', 4)  # id, type, action
        layout.put('10d', 8)  # pose (position, orientation), scale
        layout.put('4f', 4)  # color
        layout.put('iI?', 4)  # lifetime, frame_locked
        layout.put('I', 4)
        if points:
            layout.put(f'{3 * points}d', 8)
        layout.put('I', 4)  # colors
        layout.string(1)  # texture_resource
        layout.put('iI', 4)  # texture: header, format, data
        layout.string(1)
        layout.string(1)
        layout.put('I', 4)
        layout.put('I', 4)  # uv_coordinates
        layout.string(text)
        layout.string(1)  # mesh_resource
        layout.string(1)  # mesh_file: filename, data
        layout.put('I', 4)
        layout.put('?', 1)  # mesh_use_embedded_materials
    return struct.Struct(''.join(layout.codes))


_EMPTY = (1, b'\0')  # an empty string: its length with the NUL, and the NUL
# The fields after uv_coordinates' length that the scene leaves empty, up to text.
_BEFORE_TEXT = (0, *_EMPTY, 0, 0, *_EMPTY, *_EMPTY, 0, 0)
_AFTER_TEXT = (*_EMPTY, *_EMPTY, 0, False)


def _marker_values(marker: Marker, frame_id: bytes, ns: bytes, text: bytes
                   ) -> Tuple[Any, ...]:
    return (*split_stamp(marker.stamp_ns), len(frame_id), frame_id, len(ns), ns,
            marker.marker_id, marker.marker_type, marker.action, *marker.position,
            *marker.orientation, *marker.scale, *marker.color,
            *split_stamp(marker.lifetime_ns), marker.frame_locked, len(marker.points),
            *(value for point in marker.points for value in point), *_BEFORE_TEXT,
            len(text), text, *_AFTER_TEXT)


def encode_marker_array(markers: Sequence[Marker]) -> bytes:
    """Serialize a visualization_msgs/MarkerArray of these markers (little-endian CDR).

    The layout of a scene (the same strings and point counts every time) is worked out once.
    """
    values: list[Any] = [len(markers)]
    shape = []
    for marker in markers:
        frame_id, ns, text = (item.encode('utf-8') + b'\0'
                              for item in (marker.frame_id, marker.ns, marker.text))
        values += _marker_values(marker, frame_id, ns, text)
        shape.append((len(frame_id), len(ns), len(marker.points), len(text)))
    return LITTLE_ENDIAN_CDR + _marker_array_struct(tuple(shape)).pack(*values)


class _Reader:
    """Reads CDR fields in order from a serialized message, aligned as written."""

    def __init__(self, data: Serialized) -> None:
        self.order = _byte_order(data)
        self.data = data
        self.position = _HEADER

    def take(self, code: str, size: int) -> Tuple[Any, ...]:
        self.position += -(self.position - _HEADER) % size
        layout = struct.Struct(self.order + code)
        if self.position + layout.size > len(self.data):
            raise CdrError('message ends early')
        values = layout.unpack_from(self.data, self.position)
        self.position += layout.size
        return values

    def count(self, item_size: int) -> int:
        """Read a sequence length, refusing one that could not fit in what is left."""
        (length,) = self.take('I', 4)
        if length * item_size > len(self.data) - self.position:
            raise CdrError('sequence runs past the message')
        return cast(int, length)

    def string(self) -> str:
        length = self.count(1)
        if length == 0:
            raise CdrError('bad string length')
        raw = bytes(self.data[self.position:self.position + length - 1])
        self.position += length
        return raw.decode('utf-8', 'replace')

    def stamp(self) -> int:
        sec, nanosec = self.take('iI', 4)
        return cast(int, sec * NANOSECONDS_PER_SECOND + nanosec)

    def skip_bytes(self) -> None:
        length = self.count(1)  # read before the position it moves
        self.position += length

    def doubles(self) -> Tuple[float, ...]:
        """Read a sequence of float64; an empty one has no alignment to 8."""
        count = self.count(8)
        return self.take(f'{count}d', 8) if count else ()


def decode_marker_array(data: Serialized) -> Tuple[Marker, ...]:
    """Return the markers of a serialized visualization_msgs/MarkerArray (plain CDR).

    Raises CdrError for bytes that are not a plain-CDR MarkerArray.
    """
    reader = _Reader(data)
    markers = []
    for _ in range(reader.count(1)):
        stamp_ns = reader.stamp()
        frame_id = reader.string()
        ns = reader.string()
        marker_id, marker_type, action = reader.take('iii', 4)
        pose_and_scale = reader.take('10d', 8)
        color = reader.take('4f', 4)
        lifetime = reader.stamp()
        (frame_locked,) = reader.take('?', 1)
        points = tuple(reader.take('3d', 8) for _ in range(reader.count(24)))
        reader.take(f'{4 * reader.count(16)}f', 4)  # colors
        reader.string()  # texture_resource
        reader.stamp()  # texture
        reader.string()
        reader.string()
        reader.skip_bytes()
        reader.take(f'{2 * reader.count(8)}f', 4)  # uv_coordinates
        text = reader.string()
        reader.string()  # mesh_resource
        reader.string()  # mesh_file
        reader.skip_bytes()
        reader.take('?', 1)  # mesh_use_embedded_materials
        markers.append(Marker(
            ns=ns, marker_id=marker_id, marker_type=marker_type, position=pose_and_scale[:3],
            scale=pose_and_scale[7:], color=color, stamp_ns=stamp_ns, frame_id=frame_id,
            action=action, orientation=pose_and_scale[3:7], lifetime_ns=lifetime,
            frame_locked=frame_locked, points=points, text=text))
    return tuple(markers)
