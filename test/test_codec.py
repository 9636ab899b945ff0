"""The message codec against rclpy's own serialisation, and on bytes that are not a message.

rclpy (the real one, no mocks) is the reference: what the codec writes, rclpy reads back
exactly, and what rclpy writes, the codec reads exactly. rclpy leaves arbitrary bytes in CDR
padding, so messages are compared by their values, never byte for byte.
"""

import math

from fuzz_examples import examples
from hypothesis import given, settings, strategies as st
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from rotor_impact_sim.interface import ros_conversions as conv
from rotor_impact_sim.interface.codec import (CdrError, decode_float64_multi_array,
                                              decode_joint_state, decode_marker_array,
                                              encode_clock, encode_joint_state,
                                              encode_marker_array, JointStates, Marker,
                                              NANOSECONDS_PER_SECOND, OneJointState)
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker as MarkerMessage, MarkerArray, UVCoordinate

pytestmark = pytest.mark.ros

names = st.text(st.characters(codec='utf-8', exclude_characters='\0'), max_size=12)
numbers = st.floats(allow_nan=False, width=64)
stamps = st.integers(0, 2 ** 31 * NANOSECONDS_PER_SECOND - 1)


def rclpy_joint_state(stamp_ns, frame_id, joint_names, position, velocity, effort):
    message = JointState()
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns,
                                                                    NANOSECONDS_PER_SECOND)
    message.header.frame_id = frame_id
    message.name = list(joint_names)
    message.position, message.velocity, message.effort = position, velocity, effort
    return message


@settings(max_examples=examples(200), deadline=None)
@given(name=names, stamp=stamps, values=st.tuples(numbers, numbers, numbers))
def test_one_joint_state_is_what_rclpy_reads_and_writes(name, stamp, values):
    codec = OneJointState(name)
    message = deserialize_message(codec.encode(stamp, *values), JointState)
    assert list(message.name) == [name]
    assert (message.header.stamp.sec * NANOSECONDS_PER_SECOND + message.header.stamp.nanosec
            == stamp)
    assert (message.position[0], message.velocity[0], message.effort[0]) == values
    written = serialize_message(rclpy_joint_state(stamp, '', [name], *([v] for v in values)))
    assert codec.decode(written) == (stamp, *values)


@settings(max_examples=examples(200), deadline=None)
@given(stamp=stamps, rows=st.lists(st.tuples(names, numbers, numbers, numbers), min_size=1,
                                   max_size=6))
def test_a_mechanisms_joint_states_are_what_rclpy_reads(stamp, rows):
    joint_names, position, velocity, effort = (list(column) for column in zip(*rows))
    data = JointStates(joint_names).encode(stamp, position, velocity, effort)
    message = deserialize_message(data, JointState)
    assert (message.header.stamp.sec * NANOSECONDS_PER_SECOND + message.header.stamp.nanosec
            == stamp)
    assert list(message.name) == joint_names
    assert (list(message.position), list(message.velocity), list(message.effort)) \
        == (position, velocity, [value + 0.0 for value in effort])


@given(stamp=stamps)
def test_a_mechanism_without_joints_is_an_empty_joint_state(stamp):
    data = JointStates(()).encode(stamp, (), (), ())
    assert data == encode_joint_state(stamp, (), (), (), ())
    message = deserialize_message(data, JointState)
    assert (list(message.name), list(message.position)) == ([], [])


@settings(max_examples=examples(200), deadline=None)
@given(stamp=stamps, frame_id=names, joint_names=st.lists(names, max_size=4),
       position=st.lists(numbers, max_size=4), velocity=st.lists(numbers, max_size=4),
       effort=st.lists(numbers, max_size=4))
def test_any_joint_state_decodes_as_rclpy_wrote_it(stamp, frame_id, joint_names, position,
                                                   velocity, effort):
    fields = (stamp, frame_id, tuple(joint_names), tuple(position), tuple(velocity),
              tuple(effort))
    written = serialize_message(rclpy_joint_state(*fields))
    assert decode_joint_state(written) == fields
    ours = encode_joint_state(stamp, joint_names, position, velocity, effort, frame_id)
    assert decode_joint_state(ours) == fields
    if position:  # a one-joint codec of another layout falls back to the general decoder
        decoded = OneJointState('other').decode(written)
        assert decoded[:2] == (stamp, position[0])


def test_big_endian_messages_are_read_too():
    # Big-endian CDR (encapsulation 0x0000), as a middleware on such a machine writes it: the
    # same layout with every number's bytes reversed. The one-joint 'casing' JointState has
    # its 4-byte integers and its doubles at these offsets.
    little = encode_joint_state(12 * NANOSECONDS_PER_SECOND + 5, ['casing'], [1.5], [-2.0],
                                [0.25])
    big = bytearray(little)
    big[:4] = b'\x00\x00\x00\x00'
    for offset, size in [(o, 4) for o in (4, 8, 12, 20, 24, 36, 52, 68)] + [
            (o, 8) for o in (44, 60, 76)]:
        big[offset:offset + size] = little[offset:offset + size][::-1]
    assert decode_joint_state(bytes(big)) == decode_joint_state(little)
    assert OneJointState('casing').decode(bytes(big)) == (12 * NANOSECONDS_PER_SECOND + 5,
                                                          1.5, -2.0, 0.25)


@settings(max_examples=examples(300), deadline=None)
@given(data=st.binary(max_size=120))
def test_bytes_that_are_not_a_joint_state_are_refused_with_cdr_error(data):
    try:
        decode_joint_state(data)
    except CdrError:
        pass
    try:
        OneJointState('casing').decode(data)
    except CdrError:
        pass


@settings(max_examples=examples(200), deadline=None)
@given(cut=st.integers(0, 79), flip=st.integers(0, 79), bit=st.integers(0, 7))
def test_damaged_messages_decode_or_are_refused(cut, flip, bit):
    codec = OneJointState('casing')
    data = bytearray(codec.encode(3 * NANOSECONDS_PER_SECOND, 0.001, 0.002, 0.003))
    data[flip % len(data)] ^= 1 << bit
    for damaged in (bytes(data), bytes(data[:cut])):
        try:
            stamp, position, velocity, effort = codec.decode(damaged)
        except CdrError:
            continue
        assert isinstance(stamp, int) and isinstance(position, float)


def test_a_message_without_a_position_is_refused():
    with pytest.raises(CdrError, match='without a position'):
        OneJointState('casing').decode(serialize_message(JointState()))


@given(stamp=stamps)
def test_clock_is_what_rclpy_reads(stamp):
    message = deserialize_message(encode_clock(stamp), Clock)
    assert (message.clock.sec, message.clock.nanosec) == divmod(stamp, NANOSECONDS_PER_SECOND)


def test_the_simulators_effort_of_no_contact_is_plus_zero():
    # The casing's effort is -(F_I1 + F_I2); with no contact that must read 0.0, not -0.0.
    impact = 0.0 + 0.0
    decoded = OneJointState(conv.CASING).decode(OneJointState(conv.CASING).encode(
        0, 0.0, 0.0, 0.0 - impact))
    assert math.copysign(1.0, decoded[3]) == 1.0
    negative_zero = OneJointState(conv.IMPACT_BODY).encode(0, 0.0, 0.0, -0.0)
    assert math.copysign(1.0, OneJointState(conv.IMPACT_BODY).decode(negative_zero)[3]) == 1.0


float32s = st.floats(allow_nan=False, width=32)
vectors = st.tuples(numbers, numbers, numbers)
int32s = st.integers(-2 ** 31, 2 ** 31 - 1)
markers = st.builds(
    Marker, ns=names, marker_id=int32s, marker_type=st.integers(0, 12), position=vectors,
    scale=vectors, color=st.tuples(float32s, float32s, float32s, float32s), stamp_ns=stamps,
    frame_id=names, action=st.sampled_from([0, 2, 3]),
    orientation=st.tuples(numbers, numbers, numbers, numbers), lifetime_ns=stamps,
    frame_locked=st.booleans(), points=st.lists(vectors, max_size=5).map(tuple), text=names)


def stamp_of(time_message):
    return time_message.sec * NANOSECONDS_PER_SECOND + time_message.nanosec


def fields_of(message):
    """Return the Marker fields of an rclpy visualization_msgs/Marker."""
    pose = message.pose
    return Marker(
        ns=message.ns, marker_id=message.id, marker_type=message.type,
        position=(pose.position.x, pose.position.y, pose.position.z),
        scale=(message.scale.x, message.scale.y, message.scale.z),
        color=(message.color.r, message.color.g, message.color.b, message.color.a),
        stamp_ns=stamp_of(message.header.stamp), frame_id=message.header.frame_id,
        action=message.action,
        orientation=(pose.orientation.x, pose.orientation.y, pose.orientation.z,
                     pose.orientation.w),
        lifetime_ns=stamp_of(message.lifetime), frame_locked=message.frame_locked,
        points=tuple((p.x, p.y, p.z) for p in message.points), text=message.text)


@settings(max_examples=examples(200), deadline=None)
@given(written=st.lists(markers, max_size=4))
def test_marker_arrays_are_what_rclpy_reads(written):
    message = deserialize_message(encode_marker_array(written), MarkerArray)
    assert [fields_of(marker) for marker in message.markers] == written


@settings(max_examples=examples(200), deadline=None)
@given(written=st.lists(markers, max_size=4), extras=st.binary(max_size=9))
def test_marker_arrays_rclpy_wrote_decode_to_their_fields(written, extras):
    # Fields the scene leaves empty (colors, texture, UV coordinates, mesh) are skipped.
    message = deserialize_message(encode_marker_array(written), MarkerArray)
    for marker in message.markers:
        marker.colors = [ColorRGBA(r=0.5, a=1.0)] * len(extras)
        marker.texture_resource = extras.hex()
        marker.texture.format = 'png'
        marker.texture.data = extras
        marker.uv_coordinates = [UVCoordinate(u=0.25, v=0.75)] * len(extras)
        marker.mesh_resource = 'package://x/mesh.dae'
        marker.mesh_file.data = extras
        marker.mesh_use_embedded_materials = True
    assert decode_marker_array(serialize_message(message)) == tuple(written)
    assert decode_marker_array(serialize_message(MarkerArray(markers=[MarkerMessage()]))) == (
        fields_of(MarkerMessage()),)


@settings(max_examples=examples(200), deadline=None)
@given(written=st.lists(markers, min_size=1, max_size=2), cut=st.integers(0, 10 ** 6),
       flip=st.integers(0, 10 ** 6), bit=st.integers(0, 7))
def test_damaged_marker_arrays_decode_or_are_refused(written, cut, flip, bit):
    data = bytearray(encode_marker_array(written))
    data[4 + flip % (len(data) - 4)] ^= 1 << bit
    for damaged in (bytes(data), bytes(data[:cut % len(data)])):
        try:
            decoded = decode_marker_array(damaged)
        except CdrError:
            continue
        assert all(isinstance(marker, Marker) for marker in decoded)


@settings(max_examples=examples(200), deadline=None)
@given(data=st.lists(numbers, max_size=6),
       dimensions=st.lists(st.tuples(names, st.integers(0, 2 ** 32 - 1),
                                     st.integers(0, 2 ** 32 - 1)), max_size=3))
def test_a_float64_multi_array_decodes_as_rclpy_wrote_it(data, dimensions):
    message = Float64MultiArray(data=data)
    message.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                          for label, size, stride in dimensions]
    assert decode_float64_multi_array(serialize_message(message)) == tuple(data)


@given(cut=st.integers(0, 60))
def test_a_cut_float64_multi_array_is_refused(cut):
    data = serialize_message(conv.clearance_message(0.004, 0.005))
    if cut < len(data):
        with pytest.raises(CdrError):
            decode_float64_multi_array(data[:cut])
