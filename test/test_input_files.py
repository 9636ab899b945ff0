"""Input files that must not hang, crash or flood a message: YAML and special files.

Every YAML reader of the package (parameters files, schedules, a bag's metadata.yaml, the
rosbag2 metadata record and channel QoS of its MCAP files, a node's --params-file) goes
through core.config.load_yaml, and every file it reads through core.config.open_regular_file.
These tests give each reader an alias bomb, deep nesting and a value holding itself, and
each path parameter or option a FIFO, a directory and a device; Hypothesis then varies the
documents. A reader may refuse (with its own error, naming the file) or read; it may not
hang, recurse until Python's stack is gone, or quote a value of megabytes.
"""

import os
from pathlib import Path
import time

from fuzz_examples import examples
from hypothesis import example, given, HealthCheck, settings, strategies as st
import pytest
from rotor_impact_sim.bag import metadata as bag_metadata
from rotor_impact_sim.bag.qos import profiles_from_yaml
from rotor_impact_sim.control.schedule import ClearanceSchedule, ScheduleError
from rotor_impact_sim.core import ModelParameters, ParameterError
from rotor_impact_sim.core.config import (load_yaml, MAX_YAML_DEPTH, MAX_YAML_VALUES,
                                          open_regular_file, read_ros_parameters, read_text_file,
                                          SpecialFileError)
from rotor_impact_sim.core.text import excerpt, EXCERPT_LENGTH
from rotor_impact_sim.interface.parameter_checks import override_names
from rotor_impact_sim.studies.cli import main as analyze_main
from rotor_impact_sim.tools.twin import parse_arguments
from test_bag_format import write_random_bag
from test_bag_support import run
import yaml

READ_TIME = 10.0  # s a refusal may take at most on a busy machine; a hang takes for ever
ROOT = bag_metadata.ROOT_KEY


def alias_bomb(depth=9, width=9):
    """Anchors `depth` deep, each a list of `width` aliases of the one before: width**depth."""
    lines = [f'a0: &a0 [{", ".join(["x"] * width)}]']
    lines += [f'a{i}: &a{i} [{", ".join([f"*a{i - 1}"] * width)}]' for i in range(1, depth)]
    return lines, f'*a{depth - 1}'


BOMB = alias_bomb()
DEEP = ([], '[' * 20000 + ']' * 20000)
ITSELF = (['a0: &a0 [1, *a0]'], '*a0')
HUGE_INTEGER = ([], '1' * 5000)


# --- each YAML reader, as (reader(directory, anchors, value), what it raises) -----------------
def _params(directory, anchors, value):
    path = directory / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n' + ''.join(f'    {line}\n' for line in anchors)
                    + f'    impact_mass: {value}\n')
    return path, lambda: read_ros_parameters(path, 'simulator')


def _schedule(directory, anchors, value):
    path = directory / 'schedule.yaml'
    path.write_text(''.join(f'{line}\n' for line in anchors)
                    + f'schedule:\n- {{omega: 100.0, clearance: 0.004, '
                      f'impacts_in_window: {value}}}\n')
    return path, lambda: ClearanceSchedule.from_file(path)


def _schedule_units(directory, anchors, value):
    path = directory / 'schedule.yaml'
    path.write_text(''.join(f'{line}\n' for line in anchors)
                    + f'units: {value}\nschedule:\n- {{omega: 100.0, clearance: 0.004}}\n')
    return path, lambda: ClearanceSchedule.from_file(path)


def _metadata_text(anchors, value):
    return (''.join(f'{line}\n' for line in anchors)
            + f'{ROOT}:\n  version: 9\n  storage_identifier: mcap\n'
              f'  topics_with_message_count:\n  - topic_metadata:\n      name: {value}\n'
              '      type: std_msgs/msg/String\n    message_count: 1\n'
              '  relative_file_paths: [bag_0.mcap]\n')


def _metadata(directory, anchors, value):
    bag = directory / 'bag'
    bag.mkdir()
    path = bag / bag_metadata.METADATA_FILE
    path.write_text(_metadata_text(anchors, value))
    return path, lambda: bag_metadata.read_metadata(bag)


def _serialized_metadata(directory, anchors, value):
    text = _metadata_text(anchors, value)
    return 'serialized_metadata', lambda: bag_metadata.load_serialized_metadata(text)


def _channel_qos(directory, anchors, value):
    text = ''.join(f'- {{anchor: {line.split(": ", 1)[1]}}}\n' for line in anchors)
    text += f'- history: {value}\n  depth: 10\n'
    return 'offered_qos_profiles', lambda: profiles_from_yaml(text)


READERS = {'parameters file': (_params, ParameterError),
           'schedule': (_schedule, ScheduleError),
           'schedule units': (_schedule_units, ScheduleError),
           'metadata.yaml': (_metadata, ValueError),
           'rosbag2 metadata record': (_serialized_metadata, ValueError),
           'channel QoS': (_channel_qos, ValueError)}


def read_or_refuse(reader, directory, anchors, value):
    """Run one reader on a document; return its refusal's text, or None if it read it."""
    name_in_error, read = reader[0](directory, anchors, value)
    start = time.monotonic()
    try:
        read()
        refusal = None
    except reader[1] as error:
        refusal = str(error)
        assert str(name_in_error) in refusal, refusal
        assert '\n' not in refusal and len(refusal) < 1000, refusal
    assert time.monotonic() - start < READ_TIME
    return refusal


@pytest.mark.timeout(120)
@pytest.mark.parametrize('reader', READERS)
@pytest.mark.parametrize('document, problem', [
    (BOMB, f'more than {MAX_YAML_VALUES} values'), (DEEP, f'more than {MAX_YAML_DEPTH} levels'),
    (ITSELF, 'holds an alias of itself'), (HUGE_INTEGER, 'cannot be read')],
    ids=['alias bomb', 'deep nesting', 'itself', 'huge integer'])
def test_every_yaml_reader_refuses_bombs_and_deep_nesting_naming_the_file(
        tmp_path, reader, document, problem):
    refusal = read_or_refuse(READERS[reader], tmp_path, *document)
    assert refusal is not None and problem in refusal, refusal


def test_a_nodes_params_file_that_nests_too_deeply_is_left_to_rcl(tmp_path):
    # rcl reads such a file (it refuses aliases itself); the check of the names in it must
    # neither hang nor end the node in a RecursionError.
    for name, (anchors, value) in {'deep': DEEP, 'bomb': BOMB}.items():
        (tmp_path / name).mkdir()
        path, _ = _params(tmp_path / name, anchors, value)
        assert override_names(['node', '--ros-args', '--params-file', str(path)],
                              '/simulator') == []


def test_files_of_ours_with_aliases_are_read_as_safe_load_reads_them():
    text = 'a: &x [1, 2]\nb: *x\nc: {<<: {q: 1}, r: 2}\nd: 2001-12-14\n'
    assert load_yaml(text) == yaml.safe_load(text)
    for path in Path(__file__).resolve().parent.parent.joinpath('config').glob('*.yaml'):
        assert load_yaml(path.read_text()) == yaml.safe_load(path.read_text()), path


# --- properties --------------------------------------------------------------------------------
@st.composite
def alias_documents(draw):
    """(anchor lines, value, values with aliases expanded, deepest nesting) of a document."""
    widths = draw(st.lists(st.integers(1, 14), min_size=1, max_size=9))
    nesting = draw(st.lists(st.sampled_from(['[', '{k: ', '- ']), max_size=200))
    lines = [f'a0: &a0 [{", ".join(["x"] * widths[0])}]']
    size = 1 + widths[0]
    for i, width in enumerate(widths[1:], 1):
        lines.append(f'a{i}: &a{i} [{", ".join([f"*a{i - 1}"] * width)}]')
        size = 1 + width * size
    flow = [opening for opening in nesting if opening != '- ']  # '- ' only where block style is
    closing = {'[': ']', '{k: ': '}'}
    value = ''.join(flow) + f'*a{len(widths) - 1}' + ''.join(closing[o] for o in reversed(flow))
    return lines, value, size, len(flow)


@settings(max_examples=examples(60), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(reader=st.sampled_from(sorted(READERS)), document=alias_documents())
def test_a_document_with_aliases_and_nesting_is_read_or_refused_never_hangs(
        tmp_path_factory, reader, document):
    anchors, value, expanded, depth = document
    refusal = read_or_refuse(READERS[reader], tmp_path_factory.mktemp('yaml'), anchors, value)
    if expanded > MAX_YAML_VALUES:
        assert refusal is not None and f'more than {MAX_YAML_VALUES} values' in refusal
    if depth > MAX_YAML_DEPTH:
        assert refusal is not None and 'levels deep' in refusal


@settings(max_examples=examples(100), deadline=None)
@given(text=st.text(alphabet='[]{}-:,&*ab \n01', max_size=400))
def test_load_yaml_refuses_only_with_yaml_errors(text):
    try:
        load_yaml(text)
    except yaml.YAMLError:
        pass


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False)
    | st.text(max_size=30),
    lambda inner: (st.lists(inner, max_size=5)
                   | st.dictionaries(st.text(max_size=8), inner, max_size=5)),
    max_leaves=40)


@settings(max_examples=examples(200), deadline=None)
@given(value=JSON_VALUES)
def test_what_safe_dump_writes_load_yaml_reads_back(value):
    text = yaml.safe_dump(value)
    assert load_yaml(text) == yaml.safe_load(text)


def nested(depth, width=1):
    value = ['x'] * width
    for _ in range(depth):
        value = [value] * width
    return value


@settings(max_examples=examples(200), deadline=None)
@given(value=JSON_VALUES, length=st.integers(3, 200))
@example(value={'0': None, '': {'': None, "00000'": None}}, length=31)  # repr quotes it "..."
def test_an_excerpt_is_the_repr_while_short_and_never_longer_than_asked(value, length):
    text = excerpt(value, length)
    assert len(text) <= length
    if len(repr(value)) <= length:
        assert text == repr(value)
    else:
        assert text.endswith('...') and repr(value).startswith(text[:-3])


@settings(max_examples=examples(200), deadline=None)
@given(depth=st.integers(0, 3000), width=st.integers(1, 9), length=st.integers(3, 200))
def test_an_excerpt_of_an_alias_bomb_is_short_and_never_expands_it(depth, width, length):
    # Built here rather than drawn: Hypothesis's own printer recurses on a value 3000 lists deep.
    value = nested(depth, width)
    start = time.monotonic()
    text = excerpt(value, length)
    # repr() of width**depth elements would never end; a walk bounded by `length` takes ms, so
    # even a busy machine stays far inside this.
    assert time.monotonic() - start < 10.0
    assert len(text) <= length


def test_an_excerpt_of_a_huge_integer_or_text_is_short():
    assert len(excerpt(10 ** 100_000)) <= EXCERPT_LENGTH
    assert excerpt('x' * 10 ** 7) == repr('x' * (EXCERPT_LENGTH - 4))[:EXCERPT_LENGTH - 3] + '...'


# --- special files, for every path parameter and option ----------------------------------------
def special_file(directory, kind):
    """Return a path of that kind: a FIFO without writer, a directory, a device, a link."""
    if kind == 'device':
        return Path('/dev/null')
    path = directory / f'{kind}.yaml'
    if kind == 'fifo':
        os.mkfifo(path)
    elif kind == 'directory':
        path.mkdir()
    else:
        os.mkfifo(directory / 'target')
        path.symlink_to(directory / 'target')
    return path


SPECIAL_KINDS = ('fifo', 'directory', 'device', 'link to a fifo')


def _cli(main, argv):
    def run(capsys):
        assert main(argv) == 2
        return capsys.readouterr().err
    return run


def _raises(function, error_type, *arguments):
    def run(capsys):
        with pytest.raises(error_type) as raised:
            function(*arguments)
        return str(raised.value)
    return run


def path_uses(path, directory):
    """Return {what: run(capsys) -> the refusal's text} for every place a path is given."""
    out = str(directory / 'out')
    bag = directory / 'bag'
    if not bag.exists():
        bag.mkdir()
        os.symlink(path, bag / bag_metadata.METADATA_FILE)
    return {
        'open_regular_file': _raises(open_regular_file, SpecialFileError, path),
        'read_text_file': _raises(read_text_file, SpecialFileError, path),
        'parameters file': _raises(read_ros_parameters, ParameterError, path),
        'schedule file': _raises(ClearanceSchedule.from_file, ScheduleError, path),
        'metadata.yaml': _raises(bag_metadata.read_metadata, ValueError, bag),
        'analyze --params': _cli(analyze_main, ['map', '--params', str(path), '--omega', '100',
                                                '--clearances', '0.004', '--out', out]),
        'analyze bifurcation --schedule': _cli(analyze_main, [
            'bifurcation', '--clearance', 'optimal', '--schedule', str(path), '--out', out]),
        'analyze control --schedule': _cli(analyze_main, ['control', '--schedule', str(path),
                                                          '--docs', out, '--out', out]),
        'twin --params': _cli(parse_arguments, ['--params', str(path), '--no-record']),
        'twin --controller-set schedule_file': _cli(
            parse_arguments, ['--controller-set', f'schedule_file={path}', '--no-record']),
    }


PATH_USES = ('open_regular_file', 'read_text_file', 'parameters file', 'schedule file',
             'metadata.yaml', 'analyze --params', 'analyze bifurcation --schedule',
             'analyze control --schedule', 'twin --params',
             'twin --controller-set schedule_file')


@pytest.mark.timeout(300)
@settings(max_examples=examples(40), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(SPECIAL_KINDS), use=st.sampled_from(PATH_USES))
def test_every_path_refuses_a_special_file_naming_it_and_never_waits(
        tmp_path_factory, capsys, kind, use):
    directory = tmp_path_factory.mktemp('special')
    path = special_file(directory, kind)
    start = time.monotonic()
    try:
        refusal = path_uses(path, directory)[use](capsys)
    except SystemExit as exit_:  # argparse's parser.error
        assert exit_.code == 2
        refusal = capsys.readouterr().err
    assert time.monotonic() - start < READ_TIME * 3
    named = directory / 'bag' / bag_metadata.METADATA_FILE if use == 'metadata.yaml' else path
    assert 'not a regular file' in refusal and str(named) in refusal, refusal
    assert 'Traceback' not in refusal


def test_subnormal_model_parameters_are_refused_like_any_bad_value():
    for name in ('upper_clearance', 'lower_clearance', 'impact_mass', 'contact_damping'):
        for value in (1e-320, 5e-324, -1e-310):
            with pytest.raises(ParameterError, match='subnormal'):
                ModelParameters().replace(**{name: value})
    assert ModelParameters(contact_damping=0.0).contact_damping == 0.0


# --- the tools, as processes, on a bag whose metadata.yaml is hostile --------------------------
@pytest.mark.timeout(300)
@pytest.mark.parametrize('document, problem', [(BOMB, 'values'), (DEEP, 'levels deep')],
                         ids=['alias bomb', 'deep nesting'])
def test_tools_refuse_a_hostile_metadata_yaml_naming_it_and_the_repair_rewrites_it(
        tmp_path, document, problem):
    bag = tmp_path / 'bag'
    write_random_bag(bag, count=300)
    metadata = bag / bag_metadata.METADATA_FILE
    metadata.write_text(_metadata_text(*document))
    out = tmp_path / 'out'
    for module, arguments in (('rotor_impact_sim.studies.cli',
                               ['bag', str(bag), '--out', str(out), '--no-progress']),
                              ('rotor_impact_sim.nodes.replay', [str(bag)])):
        done = run(module, arguments, timeout=120.0)
        assert done.returncode == 2, (module, done.stderr)
        assert f'{metadata}: not a valid rosbag2 metadata.yaml' in done.stderr, done.stderr
        assert problem in done.stderr and 'internal error' not in done.stderr, done.stderr
    # For the repair a metadata.yaml it cannot read is one to write anew.
    check = run('rotor_impact_sim.bag.repair', ['--check', str(bag)], timeout=120.0)
    assert check.returncode == 1 and 'metadata.yaml: needs to be written' in check.stdout, check
    assert run('rotor_impact_sim.bag.repair', [str(bag)], timeout=120.0).returncode == 0
    assert bag_metadata.read_metadata(bag).message_count == 300
