"""The scene of the machine against the state it is drawn from, exactly and over random states.

Every displacement is drawn at its part's place at rest plus DISPLACEMENT_SCALE times it, so
the differences between markers are the model's coordinates scaled: the impact body's height
above the casing's is s (Y_t - Y), its top meets the upper stop's face exactly when
Y_t - Y = c_1, and so on. The scene is ROS-free; it goes through the codec here as the node
sends it.
"""

import math

from fuzz_examples import examples
from hypothesis import given, settings, strategies as st
import pytest
from rotor_impact_sim.core.simulation import TICK, TICK_COLUMNS
from rotor_impact_sim.interface.codec import decode_marker_array, encode_marker_array
from rotor_impact_sim.live import scene
from rotor_impact_sim.live.scene import (BODY_FREE_COLOR, BODY_SIDE, build_scene, CASING_HEIGHT,
                                         CONTACT_COLOR, DISPLACEMENT_SCALE as S, NAMESPACES,
                                         STOP_COLOR, STOP_SIZE)

C_1, C_2 = 0.006, 0.004  # m
TIGHT = 1e-12  # m in the scene: rounding of one sum, nothing more


def tick(t=1.25, casing=0.4e-3, body=2e-3, angle=0.3, ground=-0.7e-3, upper_force=0.0,
         lower_force=0.0):
    """Return a TICK_COLUMNS row with these values (SI units) and zeros elsewhere."""
    row = [0.0] * len(TICK_COLUMNS)
    for name, value in (('t', t), ('casing_position', casing), ('impact_body_position', body),
                        ('rotor_angle', angle), ('baseplate_position', ground),
                        ('upper_contact_force', upper_force),
                        ('lower_contact_force', lower_force)):
        row[TICK[name]] = value
    return row


def parts(markers):
    return {marker.ns: marker for marker in markers}


def z(marker):
    return marker.position[2]


def test_every_part_is_drawn_where_the_state_puts_it():
    row = tick()
    drawn = parts(build_scene(row, C_1, C_2, 'machine1/base'))
    assert z(drawn['baseplate']) == pytest.approx(S * -0.7e-3, abs=TIGHT)
    assert z(drawn['casing']) == pytest.approx(CASING_HEIGHT + S * 0.4e-3, abs=TIGHT)
    assert z(drawn['impact_body']) == pytest.approx(CASING_HEIGHT + S * 2e-3, abs=TIGHT)
    assert z(drawn['impact_body']) - z(drawn['casing']) == pytest.approx(S * (2e-3 - 0.4e-3),
                                                                         abs=TIGHT)
    # The stops' faces: where the body's top and bottom are when it reaches them.
    upper_face = z(drawn['upper_stop']) - STOP_SIZE[2] / 2
    lower_face = z(drawn['lower_stop']) + STOP_SIZE[2] / 2
    assert upper_face == pytest.approx(CASING_HEIGHT + S * (0.4e-3 + C_1) + BODY_SIDE / 2,
                                       abs=TIGHT)
    assert lower_face == pytest.approx(CASING_HEIGHT + S * (0.4e-3 - C_2) - BODY_SIDE / 2,
                                       abs=TIGHT)
    assert drawn['impact_body'].scale == (BODY_SIDE,) * 3
    # The unbalance: on the rotor, at the angle Phi from its axis.
    rotor, unbalance = drawn['rotor'], drawn['unbalance']
    dx = unbalance.position[0] - rotor.position[0]
    dz = unbalance.position[2] - rotor.position[2]
    assert math.atan2(dz, dx) == pytest.approx(0.3, abs=1e-12)
    assert math.hypot(dx, dz) == pytest.approx(scene.UNBALANCE_RADIUS, abs=TIGHT)
    assert z(rotor) == z(drawn['casing'])


def test_the_body_touches_a_stop_exactly_when_it_reaches_the_clearance():
    for casing in (-1e-3, 0.0, 0.37e-3):
        at_upper = parts(build_scene(tick(casing=casing, body=casing + C_1), C_1, C_2, 'base'))
        top = z(at_upper['impact_body']) + BODY_SIDE / 2
        assert top == pytest.approx(z(at_upper['upper_stop']) - STOP_SIZE[2] / 2, abs=1e-9)
        at_lower = parts(build_scene(tick(casing=casing, body=casing - C_2), C_1, C_2, 'base'))
        bottom = z(at_lower['impact_body']) - BODY_SIDE / 2
        assert bottom == pytest.approx(z(at_lower['lower_stop']) + STOP_SIZE[2] / 2, abs=1e-9)


@pytest.mark.parametrize('upper_force, lower_force, body, upper, lower', [
    (0.0, 0.0, BODY_FREE_COLOR, STOP_COLOR, STOP_COLOR),
    (-250.0, 0.0, CONTACT_COLOR, CONTACT_COLOR, STOP_COLOR),  # the upper stop pushes down
    (0.0, 250.0, CONTACT_COLOR, STOP_COLOR, CONTACT_COLOR),  # the lower stop pushes up
])
def test_the_body_and_the_stop_that_pushes_it_change_colour(
        upper_force, lower_force, body, upper, lower):
    drawn = parts(build_scene(tick(upper_force=upper_force, lower_force=lower_force), C_1, C_2,
                              'base'))
    assert (drawn['impact_body'].color, drawn['upper_stop'].color,
            drawn['lower_stop'].color) == (body, upper, lower)
    assert BODY_FREE_COLOR != CONTACT_COLOR != STOP_COLOR


def test_the_springs_join_the_baseplate_to_the_casing():
    drawn = parts(build_scene(tick(), C_1, C_2, 'base'))
    points = drawn['suspension'].points
    assert drawn['suspension'].marker_type == scene.LINE_LIST and len(points) % 2 == 0
    heights = [point[2] for point in points]
    baseplate_top = z(drawn['baseplate']) + scene.BASEPLATE_SIZE[2] / 2
    casing_bottom = z(drawn['casing']) - scene.CASING_SIZE[2] / 2
    assert min(heights) == pytest.approx(baseplate_top, abs=TIGHT)
    assert max(heights) == pytest.approx(casing_bottom, abs=TIGHT)


def test_parts_keep_their_namespaces_ids_frame_and_the_tick_stamp():
    markers = build_scene(tick(t=2.000123456789), C_1, C_2, 'machine1/base')
    assert tuple(marker.ns for marker in markers) == NAMESPACES
    assert {marker.marker_id for marker in markers} == {0}
    assert {marker.frame_id for marker in markers} == {'machine1/base'}
    assert {marker.stamp_ns for marker in markers} == {2_000_123_457}
    assert {marker.action for marker in markers} == {0}  # ADD: replaces the one shown
    note = parts(markers)['scale_note']
    assert note.marker_type == scene.TEXT_VIEW_FACING
    assert f'x{S:g}' in note.text and '1 mm' in note.text


finite_displacement = st.floats(-0.05, 0.05)
forces = st.sampled_from([0.0, 0.0, -1.0, 1.0, -3e4, 3e4])


@settings(max_examples=examples(300), deadline=None)
@given(t=st.floats(0.0, 1e6), casing=finite_displacement, body=finite_displacement,
       angle=st.floats(-1e4, 1e4), ground=finite_displacement, upper_force=forces,
       lower_force=forces, upper_clearance=st.floats(1e-6, 0.05),
       lower_clearance=st.floats(1e-6, 0.05))
def test_property_any_state_is_drawn_consistently(t, casing, body, angle, ground, upper_force,
                                                  lower_force, upper_clearance,
                                                  lower_clearance):
    row = tick(t, casing, body, angle, ground, upper_force, lower_force)
    markers = build_scene(row, upper_clearance, lower_clearance, 'base')
    assert tuple(marker.ns for marker in markers) == NAMESPACES
    for marker in markers:
        assert all(math.isfinite(v) for v in marker.position + marker.scale + marker.color)
        assert all(math.isfinite(v) for point in marker.points for v in point)
    drawn = parts(markers)
    tolerance = 1e-9
    relative = body - casing
    assert z(drawn['impact_body']) - z(drawn['casing']) == pytest.approx(S * relative,
                                                                         abs=tolerance)
    assert z(drawn['casing']) - CASING_HEIGHT == pytest.approx(S * casing, abs=tolerance)
    assert z(drawn['baseplate']) == pytest.approx(S * ground, abs=tolerance)
    # The gap between the body and each stop's face is the clearance left, scaled.
    body_top = z(drawn['impact_body']) + BODY_SIDE / 2
    body_bottom = z(drawn['impact_body']) - BODY_SIDE / 2
    top_gap = z(drawn['upper_stop']) - STOP_SIZE[2] / 2 - body_top
    bottom_gap = body_bottom - (z(drawn['lower_stop']) + STOP_SIZE[2] / 2)
    assert top_gap == pytest.approx(S * (upper_clearance - relative), abs=tolerance)
    assert bottom_gap == pytest.approx(S * (lower_clearance + relative), abs=tolerance)
    contact = upper_force < 0.0 or lower_force > 0.0
    assert drawn['impact_body'].color == (CONTACT_COLOR if contact else BODY_FREE_COLOR)
    assert (drawn['upper_stop'].color == CONTACT_COLOR) == (upper_force < 0.0)
    assert (drawn['lower_stop'].color == CONTACT_COLOR) == (lower_force > 0.0)
    assert decode_marker_array(encode_marker_array(markers)) == tuple(markers)
