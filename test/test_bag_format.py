"""The ROS-free bag layer against rosbag2's format and two independent readers.

No ROS node runs here: messages are serialized with `rosbags` (an encoder independent of both
rclpy and rotor_impact_sim), written with rotor_impact_sim.bag, and read back with the `mcap`
library (+ its ROS 2 decoder), `rosbags` and rotor_impact_sim's own reader. The expected
schema, QoS and metadata texts are transcribed from rosbag2's sources (rosbag2_cpp
local_message_definition_source.cpp, rosbag2_storage yaml.hpp and qos.cpp, rosbag2_storage_mcap
mcap_storage.cpp), not produced by the code under test.
"""

import os
from pathlib import Path
import random
import shutil
import sys

import numpy as np
import pytest
from rotor_impact_sim.bag import (BagPathError, BagReader, BagWriter, QosProfile,
                                  read_joint_states)
from rotor_impact_sim.bag import message_definitions
from rotor_impact_sim.bag import qos as bag_qos
from rotor_impact_sim.bag.repair import main as repair_main, repair
from test_bag_support import mcap_files, read_with_mcap, read_with_rosbags, run_on_small_disk
import yaml

DELIMITER = '=' * 80

# rosbag2_storage yaml.hpp, convert<BagMetadata>::encode, in order (version 9).
BAG_KEYS = ['version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
            'topics_with_message_count', 'compression_format', 'compression_mode',
            'relative_file_paths', 'files', 'custom_data', 'ros_distro']
TOPIC_KEYS = ['name', 'type', 'serialization_format', 'offered_qos_profiles',
              'type_description_hash']
FILE_KEYS = ['path', 'starting_time', 'duration', 'message_count']
# rosbag2_storage qos.cpp, convert<rclcpp::QoS>::encode, in order.
QOS_KEYS = ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions']
INFINITE = {'sec': 9223372036, 'nsec': 854775807}  # RMW_DURATION_INFINITE


def msg_file(package, name):
    share = message_definitions.package_share_directory(package)
    assert share is not None, f'{package} not in AMENT_PREFIX_PATH'
    return (share / 'msg' / f'{name}.msg').read_text()


def typestore():
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_KILTED)


def joint_state_cdr(store, stamp_ns, names, position, velocity, effort, frame_id=''):
    types = store.types
    message = types['sensor_msgs/msg/JointState'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](
                sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
            frame_id=frame_id),
        name=list(names), position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64))
    return bytes(store.serialize_cdr(message, 'sensor_msgs/msg/JointState'))


def write_random_bag(directory, compression='zstd', count=3000, flush_every=400, seed=1,
                     **options):
    """Write a bag of random raw messages on three topics; returns (expected, BagInfo)."""
    rng = random.Random(seed)
    bag = BagWriter(directory, compression=compression, **options)
    topics = [('/a', 'sensor_msgs/msg/JointState', [QosProfile()]),
              ('/b', 'std_msgs/msg/String', [QosProfile(reliability='best_effort', depth=5)]),
              ('/c', 'sensor_msgs/msg/JointState',
               [QosProfile(durability='transient_local', depth=1),
                QosProfile(history='unknown', depth=0)])]
    ids = {name: bag.add_topic(name, type_name, profiles, f'RIHS01_{"0" * 63}{i}')
           for i, (name, type_name, profiles) in enumerate(topics)}
    expected = []
    t0 = 1_700_000_000_000_000_000
    for k in range(count):
        name = topics[k % 3][0]
        # Receive times slightly out of order within a batch, as they are across topics.
        log_time = t0 + k * 1_000_000 + rng.randrange(-300_000, 300_000)
        data = b'\x00\x01\x00\x00' + rng.randbytes(rng.randrange(0, 200))
        sequence = k // 3 + 1
        publish_time = log_time - rng.randrange(0, 10**6)
        bag.write(ids[name], log_time, publish_time, data, sequence)
        expected.append((name, log_time, publish_time, sequence, data))
        if flush_every and k % flush_every == flush_every - 1:
            bag.flush()
    return expected, bag.close()


def by_topic(expected):
    result = {}
    for name, log_time, publish_time, sequence, data in expected:
        result.setdefault(name, []).append((log_time, publish_time, sequence, data))
    for items in result.values():
        items.sort(key=lambda item: item[0])
    return result


# --- schemas ------------------------------------------------------------------------------
def test_joint_state_schema_text_is_rosbag2s():
    expected = (msg_file('sensor_msgs', 'JointState')
                + '\n' + DELIMITER + '\nMSG: std_msgs/Header\n' + msg_file('std_msgs', 'Header')
                + '\n' + DELIMITER + '\nMSG: builtin_interfaces/Time\n'
                + msg_file('builtin_interfaces', 'Time'))
    assert message_definitions.full_text('sensor_msgs/msg/JointState') == ('ros2msg', expected)


def test_dependencies_sorted_depth_first_once_each():
    _, text = message_definitions.full_text('diagnostic_msgs/msg/DiagnosticArray')
    headers = [line for line in text.splitlines() if line.startswith('MSG: ')]
    # std::set order at each level, a dependency's own dependencies right after it.
    assert headers == ['MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
                       'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert text.count(DELIMITER) == 4


@pytest.mark.parametrize('text, expected', [
    ('int32 a\nfloat64[] b\nstring<=5 c\n', []),
    ('Header header\nfoo_msgs/Bar[3] bars\n# other_msgs/Comment c\n',
     ['foo_msgs/Bar', 'pkg/Header']),
    ('uint8 CONSTANT=1\nbuiltin_interfaces/Time[<=4] stamps\nPoint p 0\n',
     ['builtin_interfaces/Time', 'pkg/Point']),
    ('  geometry_msgs/Vector3 v  # trailing comment\n', ['geometry_msgs/Vector3']),
])
def test_dependency_parsing_uses_rosbag2s_regular_expression(text, expected):
    assert message_definitions.msg_dependencies(text, 'pkg') == expected


def test_idl_fallback_and_unknown_types(tmp_path):
    prefix = tmp_path / 'prefix'
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'idl_pkg').touch()
    (prefix / 'share' / 'idl_pkg' / 'msg').mkdir(parents=True)
    (prefix / 'share' / 'idl_pkg' / 'msg' / 'A.idl').write_text(
        '#include "idl_pkg/msg/B.idl"\nmodule idl_pkg { module msg { struct A { B b; }; }; };\n')
    (prefix / 'share' / 'idl_pkg' / 'msg' / 'B.idl').write_text('struct B { float x; };\n')
    source = message_definitions.DefinitionSource([str(prefix)])
    encoding, text = source.full_text('idl_pkg/msg/A')
    assert encoding == 'ros2idl'
    assert text == (DELIMITER + '\nIDL: idl_pkg/msg/A\n#include "idl_pkg/msg/B.idl"\n'
                    'module idl_pkg { module msg { struct A { B b; }; }; };\n\n' + DELIMITER
                    + '\nIDL: idl_pkg/msg/B\nstruct B { float x; };\n')
    assert source.full_text('not a type') == ('unknown', '')
    with pytest.raises(message_definitions.DefinitionNotFound):
        source.full_text('idl_pkg/msg/Missing')


def test_definitions_are_found_in_this_pythons_prefix_without_ament_prefix_path(monkeypatch):
    # The ROS wheels put share/ into sys.prefix: a recorder started from an unsourced venv
    # must still write complete schemas (rosbags cannot open a bag with 'unknown' ones).
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    assert message_definitions.ament_prefixes() == [sys.prefix]
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(['/opt/a', sys.prefix]))
    assert message_definitions.ament_prefixes() == ['/opt/a', sys.prefix]
    encoding, text = message_definitions.DefinitionSource(
        [sys.prefix]).full_text('sensor_msgs/msg/JointState')
    assert encoding == 'ros2msg' and 'MSG: std_msgs/Header' in text


# --- QoS and metadata ---------------------------------------------------------------------
def test_offered_qos_text_is_what_yaml_cpp_writes():
    profiles = [QosProfile(history='unknown', depth=0, reliability='reliable',
                           durability='volatile'),
                QosProfile(history='keep_last', depth=10, reliability='best_effort',
                           durability='transient_local', lifespan=(10, 0))]
    assert bag_qos.format_profiles_yaml(profiles) == (
        '- history: unknown\n  depth: 0\n  reliability: reliable\n  durability: volatile\n'
        '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  liveliness: automatic\n'
        '  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  avoid_ros_namespace_conventions: false\n'
        '- history: keep_last\n  depth: 10\n  reliability: best_effort\n'
        '  durability: transient_local\n'
        '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  lifespan:\n    sec: 10\n    nsec: 0\n'
        '  liveliness: automatic\n'
        '  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  avoid_ros_namespace_conventions: false')
    assert bag_qos.profiles_from_yaml(bag_qos.format_profiles_yaml(profiles)) == profiles
    # Version 8 (rmw enum integers), as in rosbag2's own test bags.
    version_8 = ('- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n'
                 '    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n'
                 '  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n'
                 '  avoid_ros_namespace_conventions: false')
    assert bag_qos.profiles_from_yaml(version_8) == [QosProfile(
        history='unknown', depth=0, reliability='reliable', durability='volatile',
        deadline=(0, 0), lifespan=(0, 0), liveliness='automatic',
        liveliness_lease_duration=(0, 0))]
    assert bag_qos.format_profiles_yaml([]) == '[]'


def test_metadata_yaml_is_rosbag2_version_9(tmp_path):
    expected, _ = write_random_bag(tmp_path / 'run', count=300)
    document = yaml.safe_load((tmp_path / 'run' / 'metadata.yaml').read_text())
    assert list(document) == ['rosbag2_bagfile_information']
    info = document['rosbag2_bagfile_information']
    assert list(info) == BAG_KEYS
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    log_times = [e[1] for e in expected]
    assert info['starting_time'] == {'nanoseconds_since_epoch': min(log_times)}
    assert info['duration'] == {'nanoseconds': max(log_times) - min(log_times)}
    assert info['message_count'] == 300
    assert info['relative_file_paths'] == ['run_0.mcap']
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['custom_data'] is None and isinstance(info['ros_distro'], str)
    assert [list(f) for f in info['files']] == [FILE_KEYS]
    assert info['files'][0]['message_count'] == 300
    topics = info['topics_with_message_count']
    assert [list(t) for t in topics] == [['topic_metadata', 'message_count']] * 3
    assert [list(t['topic_metadata']) for t in topics] == [TOPIC_KEYS] * 3
    assert [(t['topic_metadata']['name'], t['message_count']) for t in topics] == [
        ('/a', 100), ('/b', 100), ('/c', 100)]
    assert all(t['topic_metadata']['serialization_format'] == 'cdr' for t in topics)
    first = topics[0]['topic_metadata']['offered_qos_profiles']
    assert isinstance(first, list) and list(first[0]) == QOS_KEYS
    assert first[0] == {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                        'durability': 'volatile', 'deadline': INFINITE, 'lifespan': INFINITE,
                        'liveliness': 'automatic', 'liveliness_lease_duration': INFINITE,
                        'avoid_ros_namespace_conventions': False}
    assert [p['history'] for p in topics[2]['topic_metadata']['offered_qos_profiles']] == [
        'keep_last', 'unknown']
    # rosbag2's MCAP plugin also stores the bag metadata in the file (without the root key).
    from mcap.reader import make_reader
    with open(tmp_path / 'run' / 'run_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        records = list(reader.iter_metadata())
        channels = reader.get_summary().channels
    assert header.profile == 'ros2'
    assert [r.name for r in records] == ['rosbag2']
    assert yaml.safe_load(records[0].metadata['serialized_metadata']) == info
    assert sorted(channels[1].metadata) == ['offered_qos_profiles', 'topic_type_hash']
    assert channels[1].metadata['offered_qos_profiles'] == bag_qos.format_profiles_yaml(
        [QosProfile()])
    assert channels[1].message_encoding == 'cdr'


def test_empty_bag_metadata_and_readers(tmp_path):
    bag = BagWriter(tmp_path / 'empty')
    bag.add_topic('/never', 'std_msgs/msg/String', [QosProfile()])
    info = bag.close()
    assert info.message_count == 0
    data = yaml.safe_load((tmp_path / 'empty' / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    assert data['starting_time'] == {'nanoseconds_since_epoch': 2 ** 63 - 1}
    assert data['duration'] == {'nanoseconds': 0}
    assert data['topics_with_message_count'][0]['message_count'] == 0
    assert read_with_mcap(tmp_path / 'empty') == {}
    assert read_with_rosbags(tmp_path / 'empty') == {}


# --- writing and reading back ---------------------------------------------------------------
@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_three_readers_get_every_message_back(tmp_path, compression):
    expected, info = write_random_bag(tmp_path / 'bag', compression=compression,
                                      chunk_size=16 * 1024)
    wanted = by_topic(expected)
    assert info.message_count == len(expected)

    from mcap.reader import make_reader
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        summary = make_reader(stream, validate_crcs=True).get_summary()
    assert summary.statistics.message_count == len(expected)
    assert {summary.channels[i].topic: n
            for i, n in summary.statistics.channel_message_counts.items()} == {
                name: len(items) for name, items in wanted.items()}
    assert {i.compression for i in summary.chunk_indexes} == {
        '' if compression == 'none' else compression}
    assert len(summary.chunk_indexes) > 3
    assert sorted(s.name for s in summary.schemas.values()) == [
        'sensor_msgs/msg/JointState', 'std_msgs/msg/String']  # one schema per type
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}

    by_mcap = read_with_mcap(tmp_path / 'bag', decode=False)
    assert {t: [m[:4] for m in items] for t, items in by_mcap.items()} == wanted

    by_rosbags = read_with_rosbags(tmp_path / 'bag', decode=False)
    assert {t: [(m[0], m[1]) for m in items] for t, items in by_rosbags.items()} == {
        t: [(m[0], m[3]) for m in items] for t, items in wanted.items()}

    with BagReader(tmp_path / 'bag') as bag:
        ours = list(bag.messages())
        assert bag.finalised and not bag.problems
        assert bag.topics['/c'].offered_qos_profiles[1].history == 'unknown'
    assert [m.log_time for m in ours] == sorted(m.log_time for m in ours)
    mine = {}
    for m in ours:
        mine.setdefault(m.topic, []).append((m.log_time, m.publish_time, m.sequence, m.data))
    assert mine == wanted


def test_splits_by_size_and_by_duration(tmp_path):
    expected, info = write_random_bag(tmp_path / 'by_size', count=3000,
                                      max_file_size=60 * 1024, chunk_size=8 * 1024)
    files = mcap_files(tmp_path / 'by_size')
    assert len(files) == len(info.files) >= 4
    assert [f.name for f in files] == [f'by_size_{i}.mcap' for i in range(len(files))]
    assert all(f.stat().st_size < 60 * 1024 + 8 * 1024 + 16 * 1024 for f in files)
    assert sum(f.message_count for f in info.files) == len(expected)

    duration_expected, duration_info = write_random_bag(
        tmp_path / 'by_time', count=3000, max_file_duration=500_000_000)  # 0.5 s of 3 s
    assert len(duration_info.files) in (6, 7)
    for f in duration_info.files:
        assert f.duration < 500_000_000 + 1_000_000

    for directory, wanted in ((tmp_path / 'by_size', expected),
                              (tmp_path / 'by_time', duration_expected)):
        want = by_topic(wanted)
        by_mcap = read_with_mcap(directory, decode=False)
        # Files are read one after the other: sort per topic for the comparison.
        assert {t: sorted(m[:4] for m in items) for t, items in by_mcap.items()} == {
            t: sorted(items) for t, items in want.items()}
        by_rosbags = read_with_rosbags(directory, decode=False)
        assert sum(len(v) for v in by_rosbags.values()) == len(wanted)
        with BagReader(directory) as bag:
            assert sum(1 for _ in bag.messages()) == len(wanted)
            assert bag.message_count == len(wanted)


def test_never_overwrites_and_validates_the_output_path(tmp_path):
    existing = tmp_path / 'existing'
    existing.mkdir()
    (existing / 'keep.txt').write_text('precious')
    with pytest.raises(BagPathError, match='already exists'):
        BagWriter(existing)
    assert sorted(os.listdir(existing)) == ['keep.txt']
    (tmp_path / 'a_file').write_text('x')
    with pytest.raises(BagPathError, match='already exists'):
        BagWriter(tmp_path / 'a_file')
    with pytest.raises(BagPathError, match='does not exist'):
        BagWriter(tmp_path / 'missing' / 'bag')
    with pytest.raises(BagPathError, match='empty'):
        BagWriter('  ')
    with pytest.raises(BagPathError, match='does not name'):
        BagWriter(str(tmp_path) + '/..')
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / 'locked'
        locked.mkdir(mode=0o500)
        with pytest.raises(BagPathError, match='not writable'):
            BagWriter(locked / 'bag')
    with pytest.raises(ValueError, match='compression'):
        BagWriter(tmp_path / 'bad', compression='gzip')
    assert not (tmp_path / 'bad').exists()


FULL_DISK_SCRIPT = """
import random, sys
from rotor_impact_sim.bag import BagWriter, BagWriteError, QosProfile
bag = BagWriter(sys.argv[1], compression='none', chunk_size=64 * 1024)
topic = bag.add_topic('/a', 'std_msgs/msg/String', [QosProfile()])
rng = random.Random(3)
try:
    for k in range(10**6):
        bag.write(topic, 10**18 + k, 10**18 + k, b'\\x00\\x01\\x00\\x00' + rng.randbytes(100), k)
        if k % 300 == 299:
            bag.flush()
except BagWriteError as error:
    print('WRITE ERROR', error)
try:
    bag.close()
except BagWriteError as error:
    print('CLOSE REPORTS', error)  # close() finishes the bag, then reports the failure
"""


def test_full_disk_is_a_clear_error_that_closes_what_is_written(tmp_path):
    result = run_on_small_disk('2m', tmp_path / 'disk', tmp_path / 'out',
                               [sys.executable, '-c', FULL_DISK_SCRIPT,
                                str(tmp_path / 'disk' / 'full')])
    if result is None:
        pytest.skip('this machine cannot mount a small file system in a mount namespace')
    assert 'WRITE ERROR' in result.stdout and 'disk full' in result.stdout, (
        result.stdout + result.stderr)
    assert 'CLOSE REPORTS' in result.stdout
    # The failed chunk was cut off and the bag closed (summary, footer, metadata.yaml) into
    # the space the reserve freed: both readers open it through its summary.
    bag = tmp_path / 'out' / 'full'
    assert sorted(os.listdir(bag)) == ['full_0.mcap', 'metadata.yaml']  # no reserve left
    by_mcap = read_with_mcap(bag, decode=False)['/a']
    assert [m[2] for m in by_mcap] == list(range(len(by_mcap)))  # a prefix, no gaps
    assert len(by_mcap) > 5000
    assert len(read_with_rosbags(bag, decode=False)['/a']) == len(by_mcap)
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())
    assert metadata['rosbag2_bagfile_information']['message_count'] == len(by_mcap)


# A split whose closing file meets a full disk. Every write after the first splits
# (max_file_size 1 byte); the first message is larger than a page, and so is the summary (30
# topics), so neither fits in the slack of the file's last page once a filler has taken every
# free page.
SPLIT_ON_FULL_DISK_SCRIPT = """
import os, sys
from rotor_impact_sim.bag import BagWriter, BagWriteError, QosProfile
directory = sys.argv[1]
bag = BagWriter(directory, compression='none', max_file_size=1)
topics = [bag.add_topic(f'/split/topic_{i:02d}_' + 'x' * 100, 'std_msgs/msg/String',
                        [QosProfile()]) for i in range(30)]
bag.write(topics[0], 10**18, 10**18, b'\\x00\\x01\\x00\\x00' + bytes(100_000), 0)  # buffered
with open(os.path.join(os.path.dirname(directory), 'filler'), 'wb', buffering=0) as filler:
    for block in (1 << 16, 1 << 12, 1):  # every free page
        try:
            while True:
                filler.write(bytes(block))
        except OSError:
            pass
try:
    bag.write(topics[1], 10**18 + 1, 10**18 + 1, b'\\x00\\x01\\x00\\x00', 1)  # splits
except BagWriteError as error:
    print('WRITE ERROR', error)
try:
    bag.close()
except BagWriteError as error:
    print('CLOSE REPORTS', error)
"""


def test_a_full_disk_at_a_split_still_ends_in_a_finalised_bag(tmp_path):
    result = run_on_small_disk('2m', tmp_path / 'disk', tmp_path / 'out',
                               [sys.executable, '-c', SPLIT_ON_FULL_DISK_SCRIPT,
                                str(tmp_path / 'disk' / 'split')])
    if result is None:
        pytest.skip('this machine cannot mount a small file system in a mount namespace')
    output = result.stdout + result.stderr
    assert result.returncode == 0 and 'WRITE ERROR' in output and 'disk full' in output, output
    bag = tmp_path / 'out' / 'split'
    files = sorted(p.name for p in bag.iterdir())
    assert files == ['metadata.yaml', 'split_0.mcap'], files  # no empty file after it
    with BagReader(bag) as reader:
        assert reader.finalised, reader.problems
        assert reader.message_count == sum(1 for _ in reader.messages())
        reader.check_complete()
    assert sum(len(v) for v in read_with_mcap(bag, decode=False).values()) == (
        yaml.safe_load((bag / 'metadata.yaml').read_text())
        ['rosbag2_bagfile_information']['message_count'])


# --- repair -------------------------------------------------------------------------------
def test_repair_keeps_every_complete_chunk_of_a_cut_file(tmp_path):
    expected, _ = write_random_bag(tmp_path / 'whole', compression='zstd', count=1500,
                                   flush_every=100, chunk_size=1 << 20)
    whole = (tmp_path / 'whole' / 'whole_0.mcap').read_bytes()
    from mcap.reader import make_reader
    with open(tmp_path / 'whole' / 'whole_0.mcap', 'rb') as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    chunk_ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    per_chunk = 100
    summary_start = chunk_ends[-1] + chunks[-1].message_index_length
    cuts = sorted({100, chunk_ends[0] - 1, chunk_ends[0], chunk_ends[0] + 20,
                   chunk_ends[3] + chunks[3].message_index_length, summary_start + 30,
                   len(whole) - 1} | set(range(200, len(whole), len(whole) // 8)))
    for cut in cuts:
        case = tmp_path / f'cut_{cut}'
        case.mkdir()
        (case / 'cut_0.mcap').write_bytes(whole[:cut])
        reports, metadata_written = repair(case)
        assert metadata_written and not reports[0].problem
        complete = sum(1 for end in chunk_ends if end <= cut)
        kept = complete * per_chunk
        assert reports[0].messages == kept, cut
        wanted = sorted(expected[:kept], key=lambda e: (e[0], e[1]))
        got = read_with_mcap(case, decode=False)
        assert sorted((t, *m[:4]) for t, items in got.items() for m in items) == wanted
        assert sum(len(v) for v in read_with_rosbags(case, decode=False).values()) == kept
        with BagReader(case) as bag:
            assert bag.finalised and bag.message_count == kept
        again, written_again = repair(case)
        assert again[0].finalised_before and not written_again
    # The whole file is already finalised: left byte for byte as it was.
    reports, _ = repair(tmp_path / 'whole' / 'whole_0.mcap')
    assert reports[0].finalised_before
    assert (tmp_path / 'whole' / 'whole_0.mcap').read_bytes() == whole


def test_repair_command_and_damage_in_the_middle(tmp_path, capsys):
    write_random_bag(tmp_path / 'bag', count=900, flush_every=100, compression='none')
    path = tmp_path / 'bag' / 'bag_0.mcap'
    data = bytearray(path.read_bytes())
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    # Drop the summary (a killed recorder) and damage the third chunk's records.
    end = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    del data[end:]
    data[chunks[2].chunk_start_offset + 80] ^= 0xFF
    path.write_bytes(bytes(data))
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    assert repair_main(['--check', str(tmp_path / 'bag')]) == 1
    assert repair_main([str(tmp_path / 'bag')]) == 1
    assert 'NOT repaired' in capsys.readouterr().out
    assert path.read_bytes() == bytes(data)  # untouched
    # --force finalises around the damaged chunk: the 8 valid chunks, before and after it.
    assert repair_main(['--force', str(tmp_path / 'bag')]) == 0
    assert sum(len(v) for v in read_with_mcap(tmp_path / 'bag', decode=False).values()) == 800
    assert sum(len(v) for v in read_with_rosbags(tmp_path / 'bag', decode=False).values()) == 800
    assert bytes(data) in path.read_bytes()  # the damaged chunk is still there, byte for byte
    assert repair_main(['--check', str(tmp_path / 'bag')]) == 0
    assert repair_main([str(tmp_path / 'nothing')]) == 2


def test_reader_reads_an_unfinalised_single_file(tmp_path):
    expected, _ = write_random_bag(tmp_path / 'bag', count=600, flush_every=100)
    source = tmp_path / 'bag' / 'bag_0.mcap'
    data = source.read_bytes()
    from mcap.reader import make_reader
    with open(source, 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    last = max(chunks, key=lambda c: c.chunk_start_offset)
    single = tmp_path / 'single.mcap'
    single.write_bytes(data[:last.chunk_start_offset + last.chunk_length // 2])
    with BagReader(single) as bag:
        assert not bag.finalised and bag.problems
        assert bag.message_count == 500
        assert bag.topics['/b'].offered_qos_profiles[0].reliability == 'best_effort'
        wanted = [e for e in expected[:500] if e[0] == '/a']
        assert len(list(bag.messages(['/a']))) == len(wanted)


# --- JointState arrays for the analysis tools ----------------------------------------------
def test_read_joint_states_as_arrays(tmp_path):
    store = typestore()
    bag = BagWriter(tmp_path / 'js', compression='lz4')
    casing = bag.add_topic('/casing/state', 'sensor_msgs/msg/JointState', [QosProfile()])
    mixed = bag.add_topic('/mixed', 'sensor_msgs/msg/JointState', [QosProfile()])
    text = bag.add_topic('/text', 'std_msgs/msg/String', [QosProfile()])
    rng = np.random.default_rng(5)
    values = rng.normal(size=(400, 3))
    for k in range(400):
        t = 10**18 + k * 10**6
        bag.write(casing, t, t, joint_state_cdr(store, k * 1_000_000, ['casing'],
                                                [values[k, 0]], [values[k, 1]],
                                                [values[k, 2]]))
        names = ['a', 'b'] if k % 2 == 0 else ['b']
        bag.write(mixed, t + 1, t, joint_state_cdr(store, k * 1_000_000, names,
                                                   [k, k + 0.5][:len(names)], [],
                                                   [-1.0] * len(names), frame_id='f' * k))
    bag.write(text, 10**18, 10**18, b'\x00\x01\x00\x00\x03\x00\x00\x00hi\x00')
    bag.close()
    states = read_joint_states(tmp_path / 'js')
    assert sorted(states) == ['/casing/state', '/mixed']
    series = states['/casing/state'].joint('casing')
    np.testing.assert_array_equal(series.position, values[:, 0])
    np.testing.assert_array_equal(series.velocity, values[:, 1])
    np.testing.assert_array_equal(series.effort, values[:, 2])
    np.testing.assert_allclose(series.t, np.arange(400) * 1e-3, rtol=0, atol=1e-12)
    assert series.log_time[0] == 10**18
    mixed_series = states['/mixed']
    assert mixed_series.joint_names == ('a', 'b')
    a, b = mixed_series.joint('a'), mixed_series.joint('b')
    np.testing.assert_array_equal(a.position[::2], np.arange(0, 400, 2))
    assert np.isnan(a.position[1::2]).all()
    np.testing.assert_array_equal(b.position[1::2], np.arange(1, 400, 2))
    np.testing.assert_array_equal(b.position[::2], np.arange(0, 400, 2) + 0.5)
    assert np.isnan(a.velocity).all() and (b.effort == -1.0).all()
    with pytest.raises(KeyError, match='casing'):
        states['/casing/state'].joint('rotor')
    with pytest.raises(ValueError, match='not a JointState'):
        read_joint_states(tmp_path / 'js', topics=['/text'])
    # A bag copied without metadata.yaml, and a single file, read the same.
    copy = tmp_path / 'copy'
    shutil.copytree(tmp_path / 'js', copy)
    (copy / 'metadata.yaml').unlink()
    single = read_joint_states(copy / 'js_0.mcap', topics=['/casing/state'])
    np.testing.assert_array_equal(single['/casing/state'].position[:, 0], values[:, 0])
    assert Path(copy / 'js_0.mcap').is_file()


def test_reader_skips_a_damaged_chunk_of_a_finalised_file_and_says_so(tmp_path):
    write_random_bag(tmp_path / 'bag', count=900, flush_every=100, compression='none')
    path = tmp_path / 'bag' / 'bag_0.mcap'
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    data = bytearray(path.read_bytes())
    data[chunks[4].chunk_start_offset + 80] ^= 0xFF  # the chunk's CRC no longer matches
    path.write_bytes(bytes(data))
    with BagReader(tmp_path / 'bag') as bag:
        assert bag.finalised
        assert sum(1 for _ in bag.messages()) == 800
        assert any('skipped' in problem for problem in bag.problems)


def test_default_bag_names_say_the_namespace_and_never_collide(tmp_path, monkeypatch):
    from rotor_impact_sim.bag import default_bag_directory
    monkeypatch.chdir(tmp_path)
    now = 1_797_000_000.0
    first = default_bag_directory('/', now)
    assert first.name.startswith('rotor_impact_sim_20') and '_rig' not in first.name
    first.mkdir()
    assert default_bag_directory('/', now).name == first.name + '_2'
    assert default_bag_directory('/plant/rig_a', now).name.startswith(
        'rotor_impact_sim_plant_rig_a_20')
