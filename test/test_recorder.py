"""The recorder node against real DDS traffic from other processes.

Every test runs the recorder (`python -m rotor_impact_sim.nodes.recorder`) and one or more test
publishers (`python -m rotor_impact_sim.bench.traffic`, which logs every message it publishes) as
separate processes, then reads the bag back with two readers independent of rotor_impact_sim
(the `mcap` library with its ROS 2 decoder, and `rosbags` with types from the bag's schemas)
and compares message for message with what was published. conftest.py isolates the session's
DDS traffic (own ROS_DOMAIN_ID, localhost only).
"""

import importlib
import json
import os
from pathlib import Path
import re
import shutil
import signal
import sys
import time

from fuzz_examples import examples
from hypothesis import given, settings, strategies as st
import pytest
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rotor_impact_sim.bag import message_definitions
from rotor_impact_sim.bag.bag_writer import running_ros_distro
from rotor_impact_sim.bag.mcap_file import McapFile
from rotor_impact_sim.bench.traffic import read_log
from rotor_impact_sim.nodes.recorded_topic import RecordedTopic
from test_bag_support import (expected_plain, mcap_files, plain, read_with_mcap,
                              read_with_rosbags, recorder_arguments, run, run_on_small_disk,
                              start, stop, wait_for, wait_for_log)
import yaml

pytestmark = pytest.mark.ros

RECORDER = 'rotor_impact_sim.nodes.recorder'
TRAFFIC = 'rotor_impact_sim.bench.traffic'
START_TIMEOUT = 30.0  # s for a process to start and discover the others (a loaded machine)
TYPE_HASH = re.compile(r'^RIHS01_[0-9a-f]{64}$')


def message_class(type_name):
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def traffic(log_path, topics, *options, sent_log=None):
    """Start a traffic publisher; topics: ['/name:Type', ...]."""
    arguments = [a for topic in topics for a in ('--topic', topic)] + list(options)
    if sent_log is not None:
        arguments += ['--log', str(sent_log)]
    return start(TRAFFIC, arguments, log_path)


def traffic_result(process, log_path, timeout=60.0):
    """Wait for a traffic publisher; returns its JSON summary."""
    process.wait(timeout=timeout)
    output = Path(log_path).read_text()
    assert process.returncode == 0, output
    return json.loads(output.strip().splitlines()[-1])


def bag_metadata(bag):
    return yaml.safe_load((Path(bag) / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']


def check_against_sent(bag, sent_types, sent, prefix_only=False):
    """Both independent readers give back exactly what was sent (or a prefix of it).

    Returns {topic: number of messages in the bag}.
    """
    by_mcap = read_with_mcap(bag)
    by_rosbags = read_with_rosbags(bag)
    counts = {}
    for topic, items in sent.items():
        cls = message_class(sent_types[topic])
        expected = [deserialize_message(data, cls) for data in items]
        recorded_mcap = by_mcap.get(topic, [])
        recorded_rosbags = by_rosbags.get(topic, [])
        counts[topic] = len(recorded_mcap)
        if prefix_only:
            expected = expected[:len(recorded_mcap)]
        assert len(recorded_mcap) == len(expected), topic
        assert len(recorded_rosbags) == len(expected), topic
        for k, (reference, by_one, by_other) in enumerate(
                zip(expected, recorded_mcap, recorded_rosbags)):
            log_time, publish_time, sequence, data, decoded = by_one
            wanted = expected_plain(reference)
            assert plain(decoded, reference) == wanted, (topic, k)
            assert plain(by_other[2], reference) == wanted, (topic, k)
            # The bytes are what DDS delivered, not a re-encoding: rclpy reads them the same.
            assert by_other[1] == data
            assert deserialize_message(data, cls) == reference, (topic, k)
            assert by_other[0] == log_time
        sequences = [m[2] for m in recorded_mcap]
        assert sequences == list(range(sequences[0], sequences[0] + len(sequences))), topic
    return counts


def joint_state_schema():
    return message_definitions.full_text('sensor_msgs/msg/JointState')[1]


def test_sigint_records_everything_published_with_each_publishers_qos(tmp_path):
    bag = tmp_path / 'bag'
    recorder = start(RECORDER, recorder_arguments(
        bag, include=['^/rec/'], exclude=['excluded$'], discovery_period=0.2),
        tmp_path / 'recorder.log')
    try:
        first = traffic(tmp_path / 'a.log', ['/rec/joint:JointState', '/rec/text:String',
                                             '/rec/excluded:String', '/other/ignored:String'],
                        '--rate', '500', '--count', '600', '--variety',
                        '--wait-for', '/rec/joint', '--wait-for', '/rec/text',
                        sent_log=tmp_path / 'a.bin')
        first_result = traffic_result(first, tmp_path / 'a.log')
        # A topic that appears only after recording started, offered with other QoS.
        second = traffic(tmp_path / 'b.log', ['/rec/late:Float64MultiArray'], '--rate', '500',
                         '--count', '400', '--variety', '--durability', 'transient_local',
                         '--depth', '20', sent_log=tmp_path / 'b.bin')
        second_result = traffic_result(second, tmp_path / 'b.log')
    finally:
        code = stop(recorder, signal.SIGINT)
    output = (tmp_path / 'recorder.log').read_text()
    assert code == 0, output
    assert first_result['acked'] and second_result['acked']

    types, sent = read_log(tmp_path / 'a.bin')
    late_types, late_sent = read_log(tmp_path / 'b.bin')
    types.update(late_types)
    sent.update(late_sent)
    for topic in ('/rec/excluded', '/other/ignored'):
        del sent[topic]
    counts = check_against_sent(bag, types, sent)
    assert counts == {'/rec/joint': 600, '/rec/text': 600, '/rec/late': 400}

    info = bag_metadata(bag)
    assert info['version'] == 9 and info['message_count'] == 1600
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {'/rec/joint', '/rec/text', '/rec/late'}
    assert {name: t['message_count'] for name, t in topics.items()} == counts
    for name, durability in (('/rec/joint', 'volatile'), ('/rec/late', 'transient_local')):
        offered = topics[name]['topic_metadata']['offered_qos_profiles']
        assert [(p['reliability'], p['durability']) for p in offered] == [
            ('reliable', durability)]
    hashes = {name: t['topic_metadata']['type_description_hash'] for name, t in topics.items()}
    assert all(TYPE_HASH.match(h) for h in hashes.values()), hashes
    assert len(set(hashes.values())) == 3  # three types

    # The channel metadata carries the same QoS and hash; the schema is the full definition.
    from mcap.reader import make_reader
    with open(mcap_files(bag)[0], 'rb') as stream:
        summary = make_reader(stream).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    assert yaml.safe_load(channels['/rec/late'].metadata['offered_qos_profiles'])[0][
        'durability'] == 'transient_local'
    assert channels['/rec/joint'].metadata['topic_type_hash'] == hashes['/rec/joint']
    schema = summary.schemas[channels['/rec/joint'].schema_id]
    assert (schema.name, schema.encoding) == ('sensor_msgs/msg/JointState', 'ros2msg')
    assert schema.data.decode() == joint_state_schema()
    assert 'recording /rec/late' in output and '/rec/excluded' not in output


def test_sigterm_with_lz4_and_splitting_loses_nothing(tmp_path):
    bag = tmp_path / 'split'
    recorder = start(RECORDER, recorder_arguments(
        bag, topics=['/split/joint', 'split/text'], compression='lz4',
        max_bag_size=120_000, max_bag_duration=0.6, chunk_size=32_768),
        tmp_path / 'recorder.log')
    try:
        publisher = traffic(tmp_path / 'traffic.log', ['/split/joint:JointState',
                                                       '/split/text:String'],
                            '--rate', '1000', '--count', '1500', '--variety',
                            sent_log=tmp_path / 'sent.bin')
        result = traffic_result(publisher, tmp_path / 'traffic.log')
    finally:
        code = stop(recorder, signal.SIGTERM)
    assert code == 0, (tmp_path / 'recorder.log').read_text()
    assert result['acked']
    types, sent = read_log(tmp_path / 'sent.bin')
    assert check_against_sent(bag, types, sent) == {'/split/joint': 1500, '/split/text': 1500}
    info = bag_metadata(bag)
    files = mcap_files(bag)
    assert len(files) >= 3 and len(info['files']) == len(files)
    assert info['relative_file_paths'] == [f'split_{i}.mcap' for i in range(len(files))]
    for path in files:
        mcap_file = McapFile(path)
        assert mcap_file.finalised
        assert {c.compression for c in (ref.index for ref in mcap_file.chunks)} == {'lz4'}
        mcap_file.close()
    assert {t['topic_metadata']['name'] for t in info['topics_with_message_count']} == {
        '/split/joint', '/split/text'}  # the topics parameter, not /rosout & co.


def test_sigkill_loses_at_most_the_last_second_and_repair_finalises(tmp_path):
    bag = tmp_path / 'killed'
    recorder = start(RECORDER, recorder_arguments(bag, topics=['/kill/a', '/kill/b']),
                     tmp_path / 'recorder.log')
    publisher = traffic(tmp_path / 'traffic.log', ['/kill/a:JointState', '/kill/b:JointState'],
                        '--rate', '1000', '--count', '5000', sent_log=tmp_path / 'sent.bin')
    try:
        assert wait_for_log(tmp_path / 'recorder.log', r'recording /kill/b', START_TIMEOUT)
        # Kill it in the middle of the stream, with a second and a half recorded.
        assert wait_for(lambda: (tmp_path / 'sent.bin').exists()
                        and (tmp_path / 'sent.bin').stat().st_size > 100_000, START_TIMEOUT)
        time.sleep(1.0)
        killed_at = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        stop(recorder, signal.SIGKILL)
        stop(publisher, signal.SIGINT)
    assert not (bag / 'metadata.yaml').exists()

    check = run('rotor_impact_sim.bag.repair', ['--check', str(bag)])
    assert check.returncode == 1, check.stdout + check.stderr
    repaired = run('rotor_impact_sim.bag.repair', [str(bag)])
    assert repaired.returncode == 0, repaired.stdout + repaired.stderr
    assert 'repaired' in repaired.stdout and 'metadata.yaml' in repaired.stdout

    types, sent = read_log(tmp_path / 'sent.bin')
    counts = check_against_sent(bag, types, sent, prefix_only=True)
    for topic, items in sent.items():
        cls = message_class(types[topic])
        stamps = [deserialize_message(data, cls).header.stamp for data in items]
        published_before = sum(1 for s in stamps
                               if s.sec * 10**9 + s.nanosec < killed_at - 1_000_000_000)
        assert counts[topic] >= published_before > 500, (topic, counts, published_before)
    info = bag_metadata(bag)
    assert info['message_count'] == sum(counts.values())
    assert sorted(os.listdir(bag)) == ['killed_0.mcap', 'metadata.yaml']


@pytest.mark.parametrize('min_free_space, problem', [
    (0, 'disk full'), (1_500_000, 'disk nearly full')])
def test_full_disk_ends_with_a_clear_error_and_a_finalised_bag(
        tmp_path, min_free_space, problem):
    disk = tmp_path / 'disk'
    publisher = traffic(tmp_path / 'traffic.log', ['/full/a:String', '/full/b:String'],
                        '--rate', '1000', '--count', '8000', '--size', '1000')
    try:
        result = run_on_small_disk('3m', disk, tmp_path / 'out', [
            sys.executable, '-m', RECORDER] + recorder_arguments(
                disk / 'bag', topics=['/full/a', '/full/b'], compression='none',
                min_free_space=min_free_space, flush_period=0.2))
    finally:
        stop(publisher, signal.SIGINT)
    if result is None:
        pytest.skip('this machine cannot mount a small file system in a mount namespace')
    output = result.stdout + result.stderr
    assert result.returncode == 1, output
    assert problem in output and 'recording stopped' in output, output
    bag = tmp_path / 'out' / 'bag'
    assert sorted(os.listdir(bag)) == ['bag_0.mcap', 'metadata.yaml']
    recorded = read_with_mcap(bag, decode=False)  # through the summary: the bag is finalised
    assert sum(len(items) for items in recorded.values()) > 1000
    for topic, items in recorded.items():
        sequences = [m[2] for m in items]
        assert sequences == list(range(sequences[0], sequences[0] + len(items))), topic
    assert bag_metadata(bag)['message_count'] == sum(len(v) for v in recorded.values())
    assert bag_metadata(bag)['ros_distro'] == running_ros_distro() != ''
    assert sum(len(v) for v in read_with_rosbags(bag, decode=False).values()) == sum(
        len(v) for v in recorded.values())


def test_too_little_free_space_at_the_start_is_refused_before_anything_is_created(tmp_path):
    disk = tmp_path / 'disk'
    result = run_on_small_disk('2m', disk, tmp_path / 'out', [
        sys.executable, '-m', RECORDER] + recorder_arguments(
            disk / 'bag', topics=['/small/a'], min_free_space=4 * 2 ** 20), timeout=60.0)
    if result is None:
        pytest.skip('this machine cannot mount a small file system in a mount namespace')
    output = result.stdout + result.stderr
    assert result.returncode == 2, output
    assert 'less than min_free_space = 4194304' in output and 'nothing was created' in output
    assert 'Traceback' not in output, output
    assert os.listdir(tmp_path / 'out') == [], os.listdir(tmp_path / 'out')


def test_a_bag_directory_removed_while_recording_stops_the_recorder_saying_so(tmp_path):
    bag = tmp_path / 'removed'
    log_path = tmp_path / 'recorder.log'
    recorder = start(RECORDER, recorder_arguments(bag, topics=['/removed/a'], flush_period=0.1),
                     log_path)
    try:
        assert wait_for_log(log_path, r'recording to', START_TIMEOUT), log_path.read_text()
        shutil.rmtree(bag)
        recorder.wait(timeout=30)
    finally:
        stop(recorder, signal.SIGKILL)
    output = log_path.read_text()
    assert recorder.returncode == 1, output
    assert 'recording stopped' in output and 'removed while recording' in output, output
    assert 'internal error' not in output and 'repair' not in output, output


def test_refuses_an_existing_output_and_invalid_parameters(tmp_path):
    existing = tmp_path / 'existing'
    existing.mkdir()
    (existing / 'keep.txt').write_text('precious')
    cases = [
        (recorder_arguments(existing), 'already exists'),
        (recorder_arguments(tmp_path / 'no' / 'such' / 'parent'), 'does not exist'),
        (recorder_arguments(tmp_path / 'a', compression='gzip'), 'compression'),
        (recorder_arguments(tmp_path / 'b', include=['(unclosed']), 'regular expression'),
        (recorder_arguments(tmp_path / 'c', flush_period=0.0), 'flush_period'),
        (recorder_arguments(tmp_path / 'd') + ['-p', 'topics:=/not/a/list'], 'topics'),
    ]
    processes = [(start(RECORDER, arguments, tmp_path / f'{k}.log'), problem, k)
                 for k, (arguments, problem) in enumerate(cases)]
    for process, problem, k in processes:
        process.wait(timeout=60)
        output = (tmp_path / f'{k}.log').read_text()
        assert process.returncode == 2, output
        assert 'invalid configuration' in output and problem in output, output
    assert sorted(os.listdir(existing)) == ['keep.txt']
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ['existing']


def test_parameters_are_read_only_once_recording(tmp_path):
    # They are read at start-up; a change accepted later would not be what the recorder does.
    recorder = start(RECORDER, recorder_arguments(tmp_path / 'bag'), tmp_path / 'recorder.log')
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('parameter_probe', context=context)
        client = node.create_client(SetParameters, 'recorder/set_parameters')
        assert client.wait_for_service(timeout_sec=START_TIMEOUT)
        request = SetParameters.Request(parameters=[
            Parameter('flush_period', value=5.0).to_parameter_msg()])
        future = client.call_async(request)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        result = future.result().results[0]
        assert not result.successful and 'read-only' in result.reason.lower(), result.reason
    finally:
        rclpy.try_shutdown(context=context)
        stop(recorder)


def test_a_publisher_of_another_type_on_a_recorded_topic_is_named_not_dropped_silently(
        tmp_path):
    bag = tmp_path / 'bag'
    recorder = start(RECORDER, recorder_arguments(bag, include=['^/changing'],
                                                  discovery_period=0.2),
                     tmp_path / 'recorder.log')
    try:
        first = traffic(tmp_path / 'a.log', ['/changing:Float64MultiArray'], '--rate', '200',
                        '--count', '100', '--wait-for', '/changing')
        traffic_result(first, tmp_path / 'a.log')
        # Nothing will subscribe to it: publish without waiting.
        second = traffic(tmp_path / 'b.log', ['/changing:String'], '--rate', '100',
                         '--count', '400', '--wait-subscribers', '0', '--node-name', 'second')
        traffic_result(second, tmp_path / 'b.log')
    finally:
        code = stop(recorder, signal.SIGINT)
    output = (tmp_path / 'recorder.log').read_text()
    assert code == 0, output
    # The node's name may not be known yet when its endpoint is: the warning says what it can.
    assert re.search(r'/changing: a new publisher \(\S+\) publishes std_msgs/msg/String, and the '
                     r'topic is recorded as std_msgs/msg/Float64MultiArray', output), output


def test_sigint_at_1_khz_stops_at_once_and_keeps_everything_received_before(tmp_path):
    bag = tmp_path / 'bag'
    recorder = start(RECORDER, recorder_arguments(bag, include=['^/fast'],
                                                  discovery_period=0.2),
                     tmp_path / 'recorder.log')
    publisher = traffic(tmp_path / 'a.log', ['/fast:JointState'], '--rate', '1000',
                        '--count', '20000', '--wait-for', '/fast')
    try:
        assert wait_for(lambda: 'recording /fast' in (tmp_path / 'recorder.log').read_text(),
                        START_TIMEOUT)
        time.sleep(2.0)
        signalled = time.time_ns()
        code = stop(recorder, signal.SIGINT)
    finally:
        stop(publisher, signal.SIGKILL)
    output = (tmp_path / 'recorder.log').read_text()
    assert code == 0, output
    messages = read_with_mcap(bag, decode=False)['/fast']
    assert len(messages) > 1000
    last_received = max(log_time for log_time, *_ in messages)
    assert (last_received - signalled) * 1e-9 < 0.2, output
    sequences = sorted(sequence for _, _, sequence, *_ in messages)
    assert sequences == list(range(sequences[0], sequences[0] + len(sequences)))


def test_on_sim_time_every_state_of_the_simulator_is_recorded(tmp_path):
    # use_sim_time gives the recorder's executor a /clock callback of rclpy's own at 1 kHz,
    # which must not keep the recorded topics waiting until their queues overflow.
    from test_simulator_node import start_simulator, stop_process
    bag = tmp_path / 'bag'
    simulator = start_simulator(tmp_path / 'simulator.log', [('publish_clock', True)])
    states = '^/(baseplate|casing|impact_body|rotor)/state$'
    recorder = start(RECORDER, recorder_arguments(bag, include=[states, '^/clock$'],
                                                  use_sim_time=True, discovery_period=0.2),
                     tmp_path / 'recorder.log')
    try:
        assert wait_for(lambda: (tmp_path / 'recorder.log').read_text().count('recording /')
                        == 5, START_TIMEOUT), (tmp_path / 'recorder.log').read_text()
        # 6 s: beside two busy processes the simulator skipped three ticks in four, and 3 s
        # gave 753 states; what is recorded must still be every state published.
        time.sleep(6.0)
        code = stop(recorder, signal.SIGINT)
    finally:
        stop_process(simulator)
    output = (tmp_path / 'recorder.log').read_text()
    assert code == 0 and 'lost before' not in output, output
    messages = read_with_mcap(bag, decode=False)
    states = [name for name in messages if name.endswith('/state')]
    assert len(states) == 4 and '/clock' in messages
    sequences = {}
    for name in states + ['/clock']:
        numbers = sorted(sequence for _, _, sequence, *_ in messages[name])
        assert len(numbers) > 1000
        assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), name
        sequences[name] = numbers
    # Ticks publish the four states together: over the time all were recorded, each tick's
    # publication is in every topic.
    first = max(numbers[0] for numbers in sequences.values())
    last = min(numbers[-1] for numbers in sequences.values())
    assert last - first > 1000


@settings(max_examples=examples(200), deadline=None)
@given(start=st.integers(1, 2 ** 40), steps=st.lists(st.integers(1, 50), max_size=60))
def test_the_gaps_in_one_publishers_sequence_numbers_are_counted_as_lost(start, steps):
    topic = RecordedTopic('/t', 'std_msgs/msg/String', object, 1, None, 'reliable',
                          'volatile', {b'one publisher'})
    sequence = start
    assert topic.note_sequence(sequence) == 0
    for step in steps:
        sequence += step
        assert topic.note_sequence(sequence) == step - 1
    assert topic.lost == sum(steps) - len(steps)
    # A number that does not grow is a new (or restarted) publisher: no loss, a new count.
    assert topic.note_sequence(1) == 0 and topic.note_sequence(3) == 1
    # Two publishers the message info does not name: their numbers interleave, say nothing.
    topic.publishers.add(b'another')
    assert topic.note_sequence(100) == 0


@settings(max_examples=examples(200), deadline=None)
@given(series=st.lists(st.lists(st.integers(1, 50), max_size=40), min_size=2, max_size=4),
       order=st.randoms(use_true_random=False))
def test_the_gaps_of_publishers_sharing_a_topic_are_counted_apart(series, order):
    """Interleaved publishers, as the message info names them: only their own gaps count."""
    topic = RecordedTopic('/t', 'std_msgs/msg/String', object, 1, None, 'reliable',
                          'volatile', {f'gid {k}'.encode() for k in range(len(series))})
    pending = [(f'gid {k}'.encode(), list(steps)) for k, steps in enumerate(series)]
    numbers = {gid: 1000 * k + 1 for k, (gid, _) in enumerate(pending)}
    for gid, number in numbers.items():
        assert topic.note_sequence(number, gid) == 0
    while any(steps for _, steps in pending):
        gid, steps = order.choice([item for item in pending if item[1]])
        step = steps.pop(0)
        numbers[gid] += step
        assert topic.note_sequence(numbers[gid], gid) == step - 1
    assert topic.lost == sum(step - 1 for steps in series for step in steps)


def test_a_second_publisher_joining_a_recorded_topic_is_not_taken_for_loss(tmp_path):
    """Two publishers on one topic (a replay beside a twin): every message, none called lost."""
    bag = tmp_path / 'bag'
    first = traffic(tmp_path / 'first.log', ['/shared:JointState'], '--rate', '500',
                    '--count', '2500')
    # The graph names the second publisher only at the next poll (2 s): its first messages
    # come in before the recorder knows there are two. It settles 0.3 s after matching, as
    # DDS may drop what a writer sends before the reader has matched it in turn.
    recorder = start(RECORDER, recorder_arguments(bag, topics=['/shared'], discovery_period=2.0),
                     tmp_path / 'recorder.log')
    try:
        assert wait_for_log(tmp_path / 'recorder.log', 'recording /shared', START_TIMEOUT), \
            (tmp_path / 'recorder.log').read_text()
        second = traffic(tmp_path / 'second.log', ['/shared:JointState'], '--rate', '500',
                         '--count', '1000', '--settle', '0.3', '--node-name', 'second')
        sent = [traffic_result(process, log, timeout=120.0)
                for process, log in ((second, tmp_path / 'second.log'),
                                     (first, tmp_path / 'first.log'))]
        code = stop(recorder, signal.SIGINT)
    finally:
        for process in (first, recorder):
            if process.poll() is None:
                stop(process, signal.SIGKILL)
    output = (tmp_path / 'recorder.log').read_text()
    assert code == 0 and 'lost' not in output, output
    messages = read_with_mcap(bag, decode=False)['/shared']
    assert len(messages) == sum(result['published']['/shared'] for result in sent), sent


def recorder_values(**changes):
    """Raw parameter values of a recorder with its defaults, some changed."""
    from rotor_impact_sim.nodes.recorder_parameters import PARAMETERS
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    values.update(changes)
    return values


TOPIC_CHARACTERS = st.sampled_from(list('/_~{}ab1 ') + ['node', 'ns'])


@settings(max_examples=examples(300), deadline=None)
@given(names=st.lists(st.lists(TOPIC_CHARACTERS, max_size=8).map(''.join), max_size=3))
def test_topics_are_valid_full_names_or_refused_in_one_line(names):
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rotor_impact_sim.nodes.recorder_parameters import (check_configuration,
                                                            ConfigurationError)
    try:
        config = check_configuration(recorder_values(topics=names), 'recorder', '/rig')
    except ConfigurationError as error:
        text = str(error)
        assert text.startswith('topics: invalid topic name ') and '\n' not in text, text
        assert ' at /' not in text, text  # no rcl source paths
        return
    for name in config.topics:
        validate_full_topic_name(name)


def test_a_topic_name_with_a_repeated_slash_is_refused():
    from rotor_impact_sim.nodes.recorder_parameters import (check_configuration,
                                                            ConfigurationError)
    with pytest.raises(ConfigurationError, match="'/a//b'.*repeated '/'"):
        check_configuration(recorder_values(topics=['/a//b']))


@settings(max_examples=examples(200), deadline=None)
@given(depth=st.integers(-2, 2 ** 65) | st.integers(2 ** 31 - 3, 2 ** 31 + 3))
def test_a_queue_depth_is_one_the_middleware_takes_or_refused(depth):
    from rclpy.qos import HistoryPolicy, QoSProfile
    from rotor_impact_sim.nodes.recorder_parameters import (check_configuration,
                                                            ConfigurationError)
    try:
        config = check_configuration(recorder_values(queue_depth=depth))
    except ConfigurationError as error:
        assert str(error).startswith('queue_depth must be'), error
        return
    QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=config.queue_depth).get_c_qos_profile()
