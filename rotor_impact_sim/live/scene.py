"""The machine as a 3D scene of markers, from one tick's state: pure geometry, no ROS.

`build_scene` turns a tick sample (a row of core.simulation.TICK_COLUMNS) and the clearances
in force into the markers the simulator publishes on scene/markers (codec.Marker values, one
per part, each with a fixed namespace and id so that a viewer updates it in place):

- the baseplate, a slab whose centre is at the ground's displacement y_z;
- the suspension: two zigzag springs from the baseplate's top to the casing's bottom;
- the casing, a translucent box whose centre is at Y;
- the rotor, a disc on the casing's front, and its unbalance, a ball on the disc at the
  angle Phi (at Phi = -pi/2 it hangs straight down, as the rotor's centre of gravity does);
- the impact damper beside the casing: the impact body, a cube whose centre is at Y_t, and
  the two stops, plates fixed to the casing whose faces the body touches exactly when it
  reaches a stop, at Y_t - Y = c_1 (upper) and -c_2 (lower), with the housing's walls
  between them; the body, and the stop it is pressed against, change colour while a stop
  pushes it (F_I1 < 0 for the upper stop, F_I2 > 0 for the lower);
- a text that says by how much the displacements are magnified.

Frame: z up (REP 103), as the model's coordinates are; x across the machine, y towards its
back, so the front faces -y. The drawn machine has a size of its own (metres in the scene:
the casing is 1.2 m wide); every displacement is added to its part's place at rest
multiplied by DISPLACEMENT_SCALE, so that the millimetres of the motion can be seen.
"""

import math
from typing import List, Sequence

from rotor_impact_sim.core.simulation import TICK
from rotor_impact_sim.interface.codec import Marker

DISPLACEMENT_SCALE = 100.0  # metres drawn per metre of displacement: 1 mm is drawn as 10 cm

# Marker types and the action, as visualization_msgs/Marker numbers them.
CUBE = 1
SPHERE = 2
CYLINDER = 3
LINE_LIST = 5
TEXT_VIEW_FACING = 9

# The drawn machine at rest [m in the scene]: sizes (x, y, z) and heights of centres.
BASEPLATE_SIZE = (1.6, 0.8, 0.08)
SPRING_LENGTH = 0.4  # between the baseplate's top and the casing's bottom, at rest
SPRING_X = (-0.45, 0.45)  # the two suspension springs
SPRING_HALF_WIDTH = 0.05  # of a zigzag
SPRING_ZIGZAGS = 6  # each one out and back
CASING_SIZE = (1.2, 0.7, 0.6)
CASING_HEIGHT = BASEPLATE_SIZE[2] / 2 + SPRING_LENGTH + CASING_SIZE[2] / 2  # its centre
ROTOR_X = -0.25  # from the casing's centre
ROTOR_DIAMETER = 0.44
ROTOR_THICKNESS = 0.12
ROTOR_Y = -(CASING_SIZE[1] + ROTOR_THICKNESS) / 2  # on the casing's front face
UNBALANCE_RADIUS = 0.16  # from the rotor's axis, drawn (the real e_T is millimetres)
UNBALANCE_DIAMETER = 0.08
UNBALANCE_Y = ROTOR_Y - (ROTOR_THICKNESS + UNBALANCE_DIAMETER) / 2  # in front of the disc
DAMPER_X = CASING_SIZE[0] / 2 + 0.3  # the impact body's axis, beside the casing
BODY_SIDE = 0.16  # the impact body's cube; at rest its centre is level with the casing's
STOP_SIZE = (0.3, 0.3, 0.03)  # the stop plates
LINE_WIDTH = 0.02
TEXT_HEIGHT = 0.08
TEXT_POSITION = (0.0, 0.0, CASING_HEIGHT + CASING_SIZE[2] / 2 + 0.5)

# Colours (red, green, blue, alpha), each exact in float32 as the message carries them.
BASEPLATE_COLOR = (0.375, 0.375, 0.375, 1.0)
SPRING_COLOR = (0.75, 0.75, 0.75, 1.0)
CASING_COLOR = (0.5, 0.625, 0.75, 0.5)
ROTOR_COLOR = (0.25, 0.375, 0.625, 1.0)
UNBALANCE_COLOR = (0.875, 0.125, 0.125, 1.0)
BODY_FREE_COLOR = (0.25, 0.75, 0.25, 1.0)
CONTACT_COLOR = (1.0, 0.5, 0.0, 1.0)  # the body and the stop that pushes it
STOP_COLOR = (0.5, 0.5, 0.5, 1.0)
TEXT_COLOR = (1.0, 1.0, 1.0, 1.0)

# The rotor disc's axis along y: the cylinder's own axis (z) turned by 90 degrees about x.
ROTOR_ORIENTATION = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))

SCALE_NOTE = (f'displacements drawn x{DISPLACEMENT_SCALE:g}: '
              f'1 mm of motion is {DISPLACEMENT_SCALE:g} mm here')
NAMESPACES = ('baseplate', 'suspension', 'casing', 'rotor', 'unbalance', 'impact_body',
              'upper_stop', 'lower_stop', 'damper_housing', 'scale_note')


def upper_stop_face(casing: float, upper_clearance: float) -> float:
    """Height [m in the scene] of the upper stop's face: the body's top touches it at c_1."""
    return CASING_HEIGHT + DISPLACEMENT_SCALE * (casing + upper_clearance) + BODY_SIDE / 2


def lower_stop_face(casing: float, lower_clearance: float) -> float:
    """Height [m in the scene] of the lower stop's face: the body's bottom touches it at c_2."""
    return CASING_HEIGHT + DISPLACEMENT_SCALE * (casing - lower_clearance) - BODY_SIDE / 2


def zigzag(x: float, bottom: float, top: float) -> List[tuple]:
    """Return a zigzag spring from (x, 0, bottom) to (x, 0, top) as LINE_LIST points."""
    corners = [(x, 0.0, bottom)]
    for k in range(1, 2 * SPRING_ZIGZAGS):
        side = SPRING_HALF_WIDTH if k % 2 else -SPRING_HALF_WIDTH
        corners.append((x + side, 0.0, bottom + (top - bottom) * k / (2 * SPRING_ZIGZAGS)))
    corners.append((x, 0.0, top))
    return [point for pair in zip(corners, corners[1:]) for point in pair]


def build_scene(sample: Sequence[float], upper_clearance: float, lower_clearance: float,
                frame_id: str) -> List[Marker]:
    """Return the scene's markers for one tick, stamped with its simulated time.

    sample: a row of TICK_COLUMNS (SI units); upper_clearance, lower_clearance: c_1, c_2 [m]
    in force; frame_id: the frame the markers are drawn in. One marker per NAMESPACES entry,
    in that order, each with id 0.
    """
    stamp_ns = round(sample[TICK['t']] * 1e9)
    casing = sample[TICK['casing_position']]
    body = sample[TICK['impact_body_position']]
    angle = sample[TICK['rotor_angle']]
    ground = sample[TICK['baseplate_position']]
    upper_pushes = sample[TICK['upper_contact_force']] < 0.0
    lower_pushes = sample[TICK['lower_contact_force']] > 0.0

    baseplate_z = DISPLACEMENT_SCALE * ground
    casing_z = CASING_HEIGHT + DISPLACEMENT_SCALE * casing
    casing_bottom = casing_z - CASING_SIZE[2] / 2
    baseplate_top = baseplate_z + BASEPLATE_SIZE[2] / 2
    upper_face = upper_stop_face(casing, upper_clearance)
    lower_face = lower_stop_face(casing, lower_clearance)
    upper_centre = upper_face + STOP_SIZE[2] / 2
    lower_centre = lower_face - STOP_SIZE[2] / 2
    wall_x = (DAMPER_X - STOP_SIZE[0] / 2, DAMPER_X + STOP_SIZE[0] / 2)
    housing = [(CASING_SIZE[0] / 2, 0.0, casing_z), (wall_x[0], 0.0, casing_z)]
    for x in wall_x:
        housing += [(x, 0.0, lower_centre), (x, 0.0, upper_centre)]
    springs = [point for x in SPRING_X for point in zigzag(x, baseplate_top, casing_bottom)]

    def marker(ns, kind, position, scale, color, **fields):
        return Marker(ns=ns, marker_id=0, marker_type=kind, position=position, scale=scale,
                      color=color, stamp_ns=stamp_ns, frame_id=frame_id, **fields)

    in_contact = upper_pushes or lower_pushes
    return [
        marker('baseplate', CUBE, (0.0, 0.0, baseplate_z), BASEPLATE_SIZE, BASEPLATE_COLOR),
        marker('suspension', LINE_LIST, (0.0, 0.0, 0.0), (LINE_WIDTH, 0.0, 0.0), SPRING_COLOR,
               points=tuple(springs)),
        marker('casing', CUBE, (0.0, 0.0, casing_z), CASING_SIZE, CASING_COLOR),
        marker('rotor', CYLINDER, (ROTOR_X, ROTOR_Y, casing_z),
               (ROTOR_DIAMETER, ROTOR_DIAMETER, ROTOR_THICKNESS), ROTOR_COLOR,
               orientation=ROTOR_ORIENTATION),
        marker('unbalance', SPHERE, (ROTOR_X + UNBALANCE_RADIUS * math.cos(angle),
                                     UNBALANCE_Y, casing_z + UNBALANCE_RADIUS * math.sin(angle)),
               (UNBALANCE_DIAMETER,) * 3, UNBALANCE_COLOR),
        marker('impact_body', CUBE, (DAMPER_X, 0.0, CASING_HEIGHT + DISPLACEMENT_SCALE * body),
               (BODY_SIDE,) * 3, CONTACT_COLOR if in_contact else BODY_FREE_COLOR),
        marker('upper_stop', CUBE, (DAMPER_X, 0.0, upper_centre), STOP_SIZE,
               CONTACT_COLOR if upper_pushes else STOP_COLOR),
        marker('lower_stop', CUBE, (DAMPER_X, 0.0, lower_centre), STOP_SIZE,
               CONTACT_COLOR if lower_pushes else STOP_COLOR),
        marker('damper_housing', LINE_LIST, (0.0, 0.0, 0.0), (LINE_WIDTH, 0.0, 0.0), STOP_COLOR,
               points=tuple(housing)),
        marker('scale_note', TEXT_VIEW_FACING, TEXT_POSITION, (0.0, 0.0, TEXT_HEIGHT), TEXT_COLOR,
               text=SCALE_NOTE),
    ]
