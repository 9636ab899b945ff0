"""scripts/draw_scene.py on bags of scenes: the picture, the panels chosen, and bad input.

Most bags are written here with the package's bag writer from scenes built by
scene.build_scene; one is recorded by the real twin (simulator and recorder over DDS), read
back by an independent reader too, as Foxglove reads a bag, and drawn. The script runs as a
user runs it, in a process of its own.
"""

import math
from pathlib import Path
import subprocess
import sys

import pytest
from rotor_impact_sim.bag.bag_writer import BagWriter
from rotor_impact_sim.core.simulation import TICK, TICK_COLUMNS
from rotor_impact_sim.interface.codec import encode_joint_state, encode_marker_array
from rotor_impact_sim.live.scene import build_scene, NAMESPACES
from test_bag_support import read_with_mcap
from test_twin import finish, start_twin, TWIN_TIMEOUT

SCRIPT = Path(__file__).resolve().parent.parent / 'scripts' / 'draw_scene.py'
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def scene_at(t, relative=0.0, upper_force=0.0, lower_force=0.0):
    row = [0.0] * len(TICK_COLUMNS)
    row[TICK['t']] = t
    row[TICK['impact_body_position']] = relative
    row[TICK['rotor_angle']] = 10.0 * t
    row[TICK['upper_contact_force']] = upper_force
    row[TICK['lower_contact_force']] = lower_force
    return encode_marker_array(build_scene(row, 0.006, 0.006, 'base'))


def write_bag(directory, with_scene=True):
    """Write a bag of 30 scenes 1/30 s apart (the 10th and 20th on a stop) and JointStates."""
    bag = BagWriter(directory)
    states = bag.add_topic('/casing/state', 'sensor_msgs/msg/JointState')
    scenes = bag.add_topic('/scene/markers', 'visualization_msgs/msg/MarkerArray')
    for k in range(30):
        t = k / 30.0
        stamp = round(t * 1e9)
        bag.write(states, 1_000_000_000 + stamp, stamp,
                  encode_joint_state(stamp, ['casing'], [0.0], [0.0], [0.0]))
        if with_scene:
            contact = {10: {'relative': 0.006, 'upper_force': -5.0},
                       20: {'relative': -0.006, 'lower_force': 5.0}}.get(k, {})
            bag.write(scenes, 1_000_000_000 + stamp, stamp, scene_at(t, **contact))
    bag.close()
    return directory


def draw(*arguments):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, arguments)],
                          capture_output=True, text=True, timeout=120)


def test_draws_the_chosen_scenes_into_a_png(tmp_path):
    bag = write_bag(tmp_path / 'bag')
    out = tmp_path / 'pictures' / 'scene.png'
    done = draw(bag, '--out', out, '--contacts')
    assert done.returncode == 0, done.stderr
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    # The last scene free (t = 29/30 s), on the upper stop (1/3 s), on the lower (2/3 s).
    assert '3 scene(s) of 30 in the bag, at 0.333 s, 0.667 s, 0.967 s' in done.stdout
    assert 'not drawn' not in done.stdout
    done = draw(bag, '--out', out, '--at', 0.5, '--at', 100)
    assert done.returncode == 0, done.stderr
    assert 'at 0.500 s, 0.967 s' in done.stdout
    done = draw(bag, '--out', out)
    assert done.returncode == 0 and '1 scene(s) of 30 in the bag, at 0.967 s' in done.stdout


def test_bad_input_is_one_line_and_exit_code_2(tmp_path):
    out = tmp_path / 'scene.png'
    bag = write_bag(tmp_path / 'bag')
    for arguments, problem in (
            ((tmp_path / 'missing', '--out', out), 'no such bag'),
            ((write_bag(tmp_path / 'no_scene', with_scene=False), '--out', out),
             'has no readable MarkerArray'),
            ((bag, '--out', out, '--topic', '/casing/state'), 'not a MarkerArray'),
            ((bag, '--out', out, '--topic', '/other/scene/markers'), 'no topic'),
            ((bag, '--out', out, '--contacts', '--at', 1.0), 'give one of them'),
            ((bag, '--out', out, '--at', math.nan), 'finite')):
        done = draw(*arguments)
        assert done.returncode == 2, (arguments, done.stderr)
        assert problem in done.stderr and 'Traceback' not in done.stderr, done.stderr
    assert not out.exists()


@pytest.mark.ros
def test_the_twin_records_its_scene_and_the_script_draws_it(tmp_path):
    bag = tmp_path / 'run'
    code, lines = finish(start_twin('--duration', '2', '--namespace', 'rig', '--no-controller',
                                    '--bag', str(bag)), TWIN_TIMEOUT)
    assert code == 0, '\n'.join(lines)
    recorded = read_with_mcap(bag)
    assert '/rig/casing/p2p' in recorded, sorted(recorded)
    scenes = [decoded for *_, decoded in recorded['/rig/scene/markers']]
    assert len(scenes) > 10
    for message in scenes:
        assert tuple(marker.ns for marker in message.markers) == NAMESPACES
        assert {marker.header.frame_id for marker in message.markers} == {'rig/base'}
    out = tmp_path / 'scene.png'
    done = draw(bag, '--out', out, '--contacts')
    assert done.returncode == 0, done.stderr
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    assert f'of {len(scenes)} in the bag' in done.stdout, done.stdout
