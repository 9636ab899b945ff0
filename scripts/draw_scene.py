#!/usr/bin/env python3
"""Draw the twin's 3D scene from a recorded bag's scene/markers, with matplotlib.

    python scripts/draw_scene.py BAG --out scene.png                  # the last scene
    python scripts/draw_scene.py BAG --out scene.png --at 4.2 --at 4.25   # one panel each
    python scripts/draw_scene.py BAG --out scene.png --contacts   # free, on each stop

BAG is a bag directory or .mcap file written by the recorder. Each --at [s of simulated time]
draws the scene whose stamp is nearest; --contacts draws the last scene with the impact body
free and the last with it on each stop; the default is the bag's last scene. The
visualization_msgs/MarkerArray messages are read with the package's bag reader and decoded
from their CDR bytes by rotor_impact_sim.interface.codec, with no ROS installation needed; the
markers' cubes, spheres, cylinders, line lists and texts are drawn at their poses (other marker
types are listed as not drawn). --topic picks the scene topic when the bag has several (one per
namespace). Exit code 2, with one line, for a bag or an option that does not fit.
"""

import argparse
import math
from pathlib import Path
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 (the backend is chosen first)
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402
import numpy as np  # noqa: E402
from rotor_impact_sim.bag.reader import BagReader  # noqa: E402
from rotor_impact_sim.core.command_line import entry_point, EXIT_USAGE  # noqa: E402
from rotor_impact_sim.interface.codec import CdrError, decode_marker_array  # noqa: E402
from rotor_impact_sim.interface.topics import SCENE_MARKERS  # noqa: E402
from rotor_impact_sim.live.scene import (  # noqa: E402
    CONTACT_COLOR, CUBE, CYLINDER, LINE_LIST, SPHERE, TEXT_VIEW_FACING)

MARKER_ARRAY_TYPE = 'visualization_msgs/msg/MarkerArray'
ROUND_FACETS = 24  # around a sphere or a cylinder
POINTS_PER_METRE = 150.0  # line widths: scene metres to matplotlib points, at this figure size
VIEW = {'elev': 12.0, 'azim': -62.0}  # from the front (-y), slightly from above


class BadInput(ValueError):
    """A bag or an option that does not fit; the message says why."""


def scene_topic(bag: BagReader, topic: str = None) -> str:
    """Return the bag's scene topic: `topic`, or the only MarkerArray named */scene/markers."""
    if topic is not None:
        if topic not in bag.topics:
            raise BadInput(f'{bag.path}: no topic {topic!r}')
        if bag.topics[topic].type_name != MARKER_ARRAY_TYPE:
            raise BadInput(f'{topic} is a {bag.topics[topic].type_name}, not a MarkerArray')
        return topic
    found = sorted(name for name, info in bag.topics.items()
                   if name.endswith('/' + SCENE_MARKERS) and info.type_name == MARKER_ARRAY_TYPE)
    if not found:
        raise BadInput(f'{bag.path}: no {SCENE_MARKERS} topic (was the simulator run with '
                       'scene_rate 0?)')
    if len(found) > 1:
        raise BadInput(f'{bag.path} has several scenes ({", ".join(found)}): pick one with '
                       '--topic')
    return found[0]


def read_scenes(path: Path, topic: str = None) -> tuple:
    """Return (topic, [(stamp [s], markers)]) of every decodable scene in the bag."""
    with BagReader(path) as bag:
        topic = scene_topic(bag, topic)
        scenes = []
        for message in bag.messages([topic]):
            try:
                markers = decode_marker_array(message.data)
            except CdrError:
                continue
            if markers:
                scenes.append((markers[0].stamp_ns * 1e-9, markers))
    if not scenes:
        raise BadInput(f'{path}: {topic} has no readable MarkerArray message')
    return topic, scenes


def rotation(quaternion) -> np.ndarray:
    """Return the 3 x 3 rotation matrix of a quaternion (x, y, z, w), normalised first."""
    x, y, z, w = np.asarray(quaternion, float) / (np.linalg.norm(quaternion) or 1.0)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def placed(marker, local: np.ndarray) -> np.ndarray:
    """Return points given in a marker's own frame (scaled by its scale) in the scene's frame."""
    return (local * np.asarray(marker.scale)) @ rotation(marker.orientation).T + marker.position


def draw_marker(ax, marker) -> bool:
    """Draw one marker; False for a type this script does not draw."""
    color = marker.color
    if marker.marker_type == CUBE:
        corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5)
                            for z in (-0.5, 0.5)])
        faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4],
                 [1, 3, 7, 5]]
        points = placed(marker, corners)
        ax.add_collection3d(Poly3DCollection([points[face] for face in faces],
                                             facecolors=[color], edgecolors=[(0, 0, 0, 0.3)],
                                             linewidths=0.3))
    elif marker.marker_type in (SPHERE, CYLINDER):
        around = np.linspace(0.0, 2 * math.pi, ROUND_FACETS + 1)
        if marker.marker_type == SPHERE:
            up = np.linspace(0.0, math.pi, ROUND_FACETS // 2 + 1)
            radius, height = np.sin(up), np.cos(up)
        else:  # the axis, then round the rim, then back to the axis: side and both ends
            radius, height = np.array([0.0, 1.0, 1.0, 0.0]), np.array([-1.0, -1.0, 1.0, 1.0])
        grid = np.stack([np.outer(np.cos(around), radius), np.outer(np.sin(around), radius),
                         np.outer(np.ones_like(around), height)], axis=-1) * 0.5
        points = placed(marker, grid.reshape(-1, 3)).reshape(grid.shape)
        ax.plot_surface(points[..., 0], points[..., 1], points[..., 2], color=color,
                        linewidth=0, shade=True)
    elif marker.marker_type == LINE_LIST:
        points = placed_points(marker)
        ax.add_collection3d(Line3DCollection(points.reshape(-1, 2, 3), colors=[color],
                                             linewidths=marker.scale[0] * POINTS_PER_METRE))
    elif marker.marker_type == TEXT_VIEW_FACING:
        ax.text(*marker.position, marker.text, color='black', ha='center',
                fontsize=8)
    else:
        return False
    return True


def placed_points(marker) -> np.ndarray:
    """Return a line marker's points in the scene's frame (its pose applies, not its scale)."""
    local = np.asarray(marker.points, float).reshape(-1, 3)
    return local @ rotation(marker.orientation).T + marker.position


def extent(markers) -> tuple:
    """Return the (low, high) corners of a box around every marker's position and points."""
    points = [np.asarray(m.position) + sign * np.asarray(m.scale) / 2 for m in markers
              for sign in (-1, 1) if m.marker_type in (CUBE, SPHERE, CYLINDER)]
    points += [p for m in markers if m.marker_type == LINE_LIST for p in placed_points(m)]
    points = np.array(points)
    return points.min(axis=0), points.max(axis=0)


def draw(scenes, out: Path, title: str) -> list:
    """Draw each (stamp, markers) scene in a panel of its own into out; return types skipped."""
    figure = plt.figure(figsize=(4.8 * len(scenes), 5.4))
    skipped = set()
    bounds = [extent(markers) for _, markers in scenes]
    low = np.min([lowest for lowest, _ in bounds], axis=0)
    high = np.max([highest for _, highest in bounds], axis=0)
    centre, half = (low + high) / 2, (high - low).max() / 2 * 1.05
    for index, (stamp, markers) in enumerate(scenes):
        # matplotlib sorts 3D shapes by their mean depth, which hides small parts in front
        # of big ones; drawn back to front instead (the view is from -y, slightly above).
        ax = figure.add_subplot(1, len(scenes), index + 1, projection='3d',
                                computed_zorder=False)
        for marker in sorted(markers, key=lambda m: -m.position[1]):
            if not draw_marker(ax, marker):
                skipped.add(marker.marker_type)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(**VIEW)
        ax.set_axis_off()
        ax.set_title(f't = {stamp:.3f} s (simulated): {contact(markers)}', fontsize=10)
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=110, bbox_inches='tight')
    plt.close(figure)
    return sorted(skipped)


def contact(markers) -> str:
    """Say where the twin's impact body is in a scene: free, or on which stop."""
    parts = {marker.ns: marker for marker in markers}
    for stop in ('upper_stop', 'lower_stop'):
        if stop in parts and parts[stop].color == CONTACT_COLOR:
            return f'impact body on the {stop.replace("_", " ")}'
    return 'impact body free'


def with_each_contact(scenes) -> list:
    """Return the last scene of each contact state the bag has: free, on either stop."""
    last = {contact(markers): (stamp, markers) for stamp, markers in scenes}
    return sorted(last.values(), key=lambda scene: scene[0])


def nearest(scenes, times) -> list:
    """Return the scene nearest each time [s] (the last scene for no times)."""
    if not times:
        return [scenes[-1]]
    stamps = np.array([stamp for stamp, _ in scenes])
    return [scenes[int(np.argmin(np.abs(stamps - t)))] for t in times]


@entry_point('draw_scene')
def main(argv=None) -> int:
    """Draw the scenes asked for; return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', type=Path, help='bag directory or .mcap file')
    parser.add_argument('--out', type=Path, required=True, help='picture to write (.png)')
    parser.add_argument('--at', type=float, action='append', default=[], metavar='SECONDS',
                        help='simulated time of a scene to draw (repeat for more panels)')
    parser.add_argument('--contacts', action='store_true',
                        help='draw the last scene with the impact body free and on each stop')
    parser.add_argument('--topic', help='the scene topic, if the bag has several')
    args = parser.parse_args(argv)
    if args.contacts and args.at:
        parser.error('--contacts and --at choose the scenes each: give one of them')
    if not all(math.isfinite(t) for t in args.at):
        parser.error(f'--at needs finite times, got {args.at}')
    try:
        topic, scenes = read_scenes(args.bag, args.topic)
    except (BadInput, OSError, ValueError) as error:
        print(f'draw_scene: {error}', file=sys.stderr)
        return EXIT_USAGE
    chosen = with_each_contact(scenes) if args.contacts else nearest(scenes, args.at)
    skipped = draw(chosen, args.out, f'{topic} of {args.bag.name}, drawn with matplotlib '
                   'from the recorded MarkerArray messages')
    print(f'draw_scene: {args.out}: {len(chosen)} scene(s) of {len(scenes)} in the bag, at '
          + ', '.join(f'{stamp:.3f} s' for stamp, _ in chosen)
          + (f'; marker types not drawn: {skipped}' if skipped else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
