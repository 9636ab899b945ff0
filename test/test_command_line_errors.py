"""Bad input to the files and options that the command lines read: one line, never a crash.

metadata.yaml of a bag (analyze bag, analyze calibrate, replay, the repair), clearance schedule
files (analyze control and bifurcation, the controller), the twin's and the benchmarks' options.
Each is refused with a ValueError (or an argparse error, exit 2) whose one line names the
problem; the properties are checked by Hypothesis on documents mutated from valid ones.
"""

import copy

from fuzz_examples import examples
from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
from rotor_impact_sim.bag import metadata as bag_metadata
from rotor_impact_sim.bag.metadata import BagInfo, FileInfo, TopicInfo
import yaml

# Any value a YAML document can hold, and often one of the awkward ones.
AWKWARD = [float('inf'), float('-inf'), float('nan'), 1e308, -1.0, 0, '', '1e999', 2 ** 64]
YAML_SCALARS = (st.sampled_from(AWKWARD) | st.none() | st.booleans() | st.integers()
                | st.text(max_size=8) | st.floats(allow_nan=True, allow_infinity=True))
YAML_VALUES = st.recursive(YAML_SCALARS, lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(st.text(max_size=6), inner, max_size=3),
                           max_leaves=6)


def paths_in(document, prefix=()):
    """Yield every key path into a nested document of dicts and lists, the root () too."""
    yield prefix
    items = (document.items() if isinstance(document, dict)
             else enumerate(document) if isinstance(document, list) else ())
    for key, value in items:
        yield from paths_in(value, prefix + (key,))


def replaced(document, path, value):
    """Return a deep copy of document with another value at path, which may be the root."""
    if not path:
        return value
    document = copy.deepcopy(document)
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = value
    return document


@st.composite
def mutated(draw, document):
    """Draw the document with one value, anywhere in it, replaced by any YAML value."""
    path = draw(st.sampled_from(list(paths_in(document))))
    return replaced(document, path, draw(st.sampled_from(AWKWARD) | YAML_VALUES))


def assert_one_line_naming(error, *words):
    text = str(error)
    assert '\n' not in text, text
    for word in words:
        assert word in text, text


# metadata.yaml of a bag

VALID_METADATA = {bag_metadata.ROOT_KEY: bag_metadata.bag_document(BagInfo(
    topics=[TopicInfo('/casing/state', 'sensor_msgs/msg/JointState', message_count=2)],
    files=[FileInfo('run_0.mcap', 1_000, 2_000, 2)], ros_distro='kilted'))}


@settings(max_examples=examples(300), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutated(VALID_METADATA))
def test_any_metadata_yaml_is_read_or_refused_in_one_line(tmp_path, document):
    (tmp_path / 'metadata.yaml').write_text(yaml.safe_dump(document), encoding='utf-8')
    try:
        info = bag_metadata.read_metadata(tmp_path)
    except ValueError as error:
        assert_one_line_naming(error, str(tmp_path / 'metadata.yaml'),
                               'not a valid rosbag2 metadata.yaml')
        return
    assert all(isinstance(f.path, str) for f in info.files)
    assert all(isinstance(t.name, str) and isinstance(t.type_name, str) for t in info.topics)


@pytest.mark.parametrize('text, words', [
    ('x: [', 'line 1'),
    (f'{bag_metadata.ROOT_KEY}: 5\n', 'metadata.yaml'),
    (f'{bag_metadata.ROOT_KEY}:\n  version: .inf\n  relative_file_paths: [a.mcap]\n',
     'infinity'),
    (f'{bag_metadata.ROOT_KEY}:\n  version: 9\n  relative_file_paths: [5]\n',
     'path must be text'),
])
def test_a_malformed_metadata_yaml_is_one_line_naming_the_file(tmp_path, text, words):
    (tmp_path / 'metadata.yaml').write_text(text, encoding='utf-8')
    with pytest.raises(ValueError) as refused:
        bag_metadata.read_metadata(tmp_path)
    assert_one_line_naming(refused.value, 'metadata.yaml', words)


# Clearance schedule files (analyze control --schedule, bifurcation --schedule, the controller)

VALID_SCHEDULE = {
    'units': {'omega': 'rad/s', 'clearance': 'm'}, 'policy': 'cliff_aware',
    'schedule': [{'omega': 60.0, 'clearance': 0.004, 'impacts_in_window': 3,
                  'no_stop_casing_p2p': 0.001},
                 {'omega': 90.0, 'clearance': 0.006, 'impacts_in_window': 0,
                  'no_stop_casing_p2p': 0.002}]}
VALID_PAIRS = {'schedule': [{'omega': 60.0, 'upper_clearance': 0.004, 'lower_clearance': 0.005},
                            {'omega': 90.0, 'upper_clearance': 0.006, 'lower_clearance': 0.006}]}


@settings(max_examples=examples(300), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutated(VALID_SCHEDULE) | mutated(VALID_PAIRS), st.sampled_from(['file', 'linear']))
def test_any_schedule_file_is_read_or_refused_in_one_line(tmp_path, document, policy):
    from rotor_impact_sim.control.schedule import ClearanceSchedule, ScheduleError
    path = tmp_path / 'schedule.yaml'
    path.write_text(yaml.safe_dump(document), encoding='utf-8')
    try:
        schedule = ClearanceSchedule.from_file(path, policy=policy)
    except ScheduleError as error:
        assert_one_line_naming(error, str(path))
        return
    low, high = schedule.omega_range
    for omega in (low - 1.0, (low + high) / 2, high + 1.0):
        assert all(0.0 < c <= 1.0 for c in schedule.clearances(omega))


@pytest.mark.parametrize('entry, words', [
    ('{omega: 60, clearance: 0.004, impacts_in_window: .inf}', 'entry 0'),
    ('{omega: 60, clearance: 0.004, impacts_in_window: [1]}', 'entry 0'),
    ('{omega: .nan, clearance: 0.004}', 'entry 0'),
    ('{omega: [', 'not valid YAML'),
])
def test_a_schedule_entry_that_is_not_numbers_is_refused_naming_it(tmp_path, entry, words):
    from rotor_impact_sim.control.schedule import ClearanceSchedule, ScheduleError
    path = tmp_path / 'schedule.yaml'
    path.write_text(f'schedule:\n- {entry}\n', encoding='utf-8')
    with pytest.raises(ScheduleError) as refused:
        ClearanceSchedule.from_file(path)
    assert_one_line_naming(refused.value, str(path), words)


def test_a_schedule_file_that_is_not_text_is_refused_naming_it(tmp_path):
    from rotor_impact_sim.control.schedule import ClearanceSchedule, ScheduleError
    path = tmp_path / 'schedule.yaml'
    path.write_bytes(b'schedule:\n- {omega: 60, clearance: \xff\xfe}\n')
    with pytest.raises(ScheduleError) as refused:
        ClearanceSchedule.from_file(path)
    assert_one_line_naming(refused.value, str(path), 'not UTF-8 text')


# rotor-impact-twin --namespace: refused before any node starts, not by the monitor after


@settings(max_examples=examples(200), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(['bad ns', '1abc', 'ok/', '/a//b', 'machine_1', '/a/b'])
       | st.text(alphabet='ab1_/ -~', max_size=8).filter(lambda text: text[:1] != '-'))
def test_a_twin_namespace_is_one_rclpy_takes_or_refused_in_one_line(capsys, namespace):
    from rclpy.validate_namespace import validate_namespace
    from rotor_impact_sim.tools.twin import parse_arguments
    try:
        options = parse_arguments(['--no-record', '--namespace', namespace])
    except SystemExit as refused:
        assert refused.code == 2
        message = capsys.readouterr().err.strip().splitlines()[-1]
        assert message.startswith('rotor-impact-twin: error: --namespace: '), message
        assert repr(namespace) in message, message
        return
    if options.namespace:
        assert validate_namespace(options.namespace)


# analyze and rotor-impact-bench: options that would be ignored or never end


def test_a_number_for_bifurcation_clearance_and_a_schedule_are_refused_together(capsys):
    from rotor_impact_sim.studies.cli import main
    code = main(['bifurcation', '--omegas', '100,110', '--clearance', '0.004', '--schedule',
                 'config/clearance_schedule_symmetric.yaml', '--no-progress'])
    assert code == 2
    assert '--schedule is read only with --clearance optimal' in capsys.readouterr().err


@given(st.lists(st.integers(1, 9), min_size=1, max_size=8))
def test_a_comma_list_is_sorted_without_repeats(values):
    from rotor_impact_sim.studies.options import parse_range
    parsed = parse_range(','.join(map(str, values)), 'omegas')
    assert parsed.tolist() == sorted({float(value) for value in values})


@pytest.mark.parametrize('argv, problem', [
    (['core', '--duration', 'inf'], '--duration must be a finite time'),
    (['core', '--repeats', '0'], '--repeats needs at least 1'),
    (['core', '--busy', '100000'], '--busy needs a count from 0 to 64, got 100000'),
    (['core', '--busy', '-1'], '--busy needs a count from 0 to 64, got -1')])
def test_the_benchmark_refuses_a_run_that_would_not_end_or_not_run(capsys, argv, problem):
    from rotor_impact_sim.bench.core import main
    with pytest.raises(SystemExit) as refused:
        main(argv)
    assert refused.value.code == 2 and problem in capsys.readouterr().err


@pytest.mark.parametrize('module, argv', [
    ('rotor_impact_sim.studies.cli', ['control', '--docs', '']),
    ('rotor_impact_sim.studies.cli', ['map', '--out', '']),
    ('rotor_impact_sim.studies.cli', ['calibrate', 'bag', '--out', '']),
    ('rotor_impact_sim.studies.cli', ['bag', '']),
    ('rotor_impact_sim.studies.calibration_study', ['--docs', '']),
    ('rotor_impact_sim.bench.core', ['scenario', '--docs', ''])])
def test_an_empty_path_is_refused_not_taken_as_the_working_directory(capsys, module, argv):
    import importlib
    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as refused:
        main(argv)
    assert refused.value.code == 2
    assert "an empty path (give '.' for the working directory)" in capsys.readouterr().err
