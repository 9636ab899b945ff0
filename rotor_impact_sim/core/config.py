"""Finding and reading the package's files: config/params.yaml and friends, without ROS.

The same YAML the simulator node loads (`/**: ros__parameters: ...`) gives the offline tools
their defaults, so a parameter changed there changes both.

Every file the package reads is opened by open_regular_file (a FIFO, a device or a directory
is refused before anything waits on it), and every YAML document, from a file or from a bag's
records, is read by load_yaml: PyYAML's safe loader, with limits that no file of ours comes near
but that a hostile one does. A few hundred bytes of nested aliases expand to billions of values
that whoever walks them (a check, a message) never finishes with, and thousands of nested
brackets exhaust Python's stack.
"""

import difflib
import fnmatch
import os
from pathlib import Path
import re
import stat
import sys
from typing import Any, cast, Collection, IO, Iterable, Union

import yaml

from .parameters import ModelParameters, ParameterError
from .text import excerpt

PACKAGE = 'rotor_impact_sim'


def share_file(relative: str | os.PathLike[str]) -> Path:
    """Path of a file of the package's share/rotor_impact_sim, e.g. 'config/params.yaml'.

    Looks, in order: the source checkout this module runs from (so that code and data come
    from one tree), the ament index (a colcon or ROS install), the Python prefix's share/ (a
    pip install). Raises FileNotFoundError naming every place looked in.
    """
    candidates = [Path(__file__).resolve().parents[2] / relative]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory(PACKAGE)) / relative)
    except Exception:  # not a ROS environment (no AMENT_PREFIX_PATH), or not in the index
        pass
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / relative)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(
        f'{relative} not found in: ' + ', '.join(str(p) for p in candidates))


# A value of a YAML document with its aliases expanded counts once, each key and value of a
# mapping too. The largest file of ours (a bag's metadata.yaml of a thousand split files) holds
# about twenty thousand; the alias bomb of nine anchors nine wide holds 9 ** 9.
MAX_YAML_VALUES = 1_000_000
# Levels of nesting in a YAML document. Ours have at most eight (a QoS duration in a bag's
# metadata.yaml); Python's stack, which PyYAML's composer recurses on, holds some hundreds.
MAX_YAML_DEPTH = 64


class SpecialFileError(ValueError):
    """A path names a FIFO, device, socket or directory where a regular file is wanted."""


class YamlLimitError(yaml.YAMLError):
    """A YAML document nests too deeply or expands, through its aliases, beyond any of ours."""


def check_regular_file(path: str | os.PathLike[str],
                       status: Union[os.stat_result, None] = None) -> None:
    """Refuse a path that is not a regular file (a FIFO, device, socket): SpecialFileError.

    Such a file would block a reader or never end. status: its os.stat result, if known.
    """
    status = os.stat(path) if status is None else status
    if not stat.S_ISREG(status.st_mode):
        kind = ('a FIFO' if stat.S_ISFIFO(status.st_mode)
                else 'a directory' if stat.S_ISDIR(status.st_mode) else 'a special file')
        raise SpecialFileError(f'{path}: {kind}, not a regular file')


def open_regular_file(path: str | os.PathLike[str], mode: str = 'r',
                      encoding: Union[str, None] = 'utf-8') -> IO[Any]:
    """Open a regular file for reading, as open(path, mode) would; refuse any other kind.

    The file is opened without waiting (O_NONBLOCK: a FIFO without a writer would block
    open() itself, and neither SIGINT nor SIGTERM ends that wait) and checked before it is
    read. Raises OSError (FileNotFoundError, ...) or SpecialFileError.
    """
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        check_regular_file(path, os.fstat(descriptor))
        os.set_blocking(descriptor, True)
        return os.fdopen(descriptor, mode, encoding=None if 'b' in mode else encoding)
    except BaseException:
        os.close(descriptor)
        raise


def read_text_file(path: str | os.PathLike[str]) -> str:
    """Return the UTF-8 text of a regular file.

    Raises OSError, SpecialFileError or UnicodeDecodeError.
    """
    with open_regular_file(path) as stream:
        text: str = stream.read()
        return text


class _LimitedLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader refusing documents nested deeper than MAX_YAML_DEPTH."""

    def __init__(self, stream: str | bytes | IO[Any]) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: int) -> yaml.Node | None:
        if self._depth >= MAX_YAML_DEPTH:
            raise YamlLimitError(f'nested more than {MAX_YAML_DEPTH} levels deep '
                                 f'({_position(self.peek_event().start_mark)})')
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _position(mark: yaml.Mark) -> str:
    return f'line {mark.line + 1}, column {mark.column + 1}'


def _check_expansion(root: yaml.Node) -> None:
    """Refuse a composed document holding more than MAX_YAML_VALUES values, or itself.

    Counted without expanding anything: each node's count is computed once, however many
    aliases name it. An alias inside the value it names would repeat it for ever.
    """
    # id(node) -> its values with aliases expanded; None while its items are counted
    counts: dict[int, int | None] = {}
    pending = [root]
    while pending:
        node = pending[-1]
        items = (node.value if isinstance(node, yaml.SequenceNode)
                 else [part for pair in node.value for part in pair]
                 if isinstance(node, yaml.MappingNode) else ())
        if id(node) not in counts:
            counts[id(node)] = None
            for item in items:
                if id(item) in counts and counts[id(item)] is None:
                    raise YamlLimitError('a value holds an alias of itself (the value at '
                                         f'{_position(item.start_mark)})')
                if id(item) not in counts:
                    pending.append(item)
            continue
        pending.pop()
        if counts[id(node)] is None:
            # Every item is counted by now: it was pending above this node.
            total = 1 + sum(cast(int, counts[id(item)]) for item in items)
            counts[id(node)] = total
            if total > MAX_YAML_VALUES:
                raise YamlLimitError('with its aliases expanded it holds more than '
                                     f'{MAX_YAML_VALUES} values, far more than any file of '
                                     'ours')


def load_yaml(source: Union[str, bytes, IO[Any]]) -> Any:
    """Return the one YAML document of source (text, or a stream), as yaml.safe_load does.

    Refused, with yaml.YAMLError (YamlLimitError for the limits): what safe_load refuses, a
    document nested deeper than MAX_YAML_DEPTH or holding, with its aliases expanded, more
    than MAX_YAML_VALUES values, and a value safe_load cannot make (an integer of more digits
    than Python converts, a date that is no date).
    """
    loader = _LimitedLoader(source)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node)
        try:
            return loader.construct_document(node)
        except (ValueError, OverflowError) as error:
            raise YamlLimitError(f'a value cannot be read: {error}') from None
    finally:
        loader.dispose()


def read_yaml_file(path: str | os.PathLike[str]) -> Any:
    """Return the YAML document of a regular file (load_yaml of its UTF-8 text).

    Raises OSError, SpecialFileError, UnicodeDecodeError or yaml.YAMLError.
    """
    with open_regular_file(path) as stream:
        return load_yaml(stream)


def _read_yaml(path: str | os.PathLike[str]) -> Any:
    """Return a YAML document; ParameterError naming the file and the problem if unreadable."""
    try:
        return read_yaml_file(path)
    except FileNotFoundError:
        raise FileNotFoundError(f'{path}: no such parameters file') from None
    except OSError as error:
        raise ParameterError(f'{path}: cannot read: {error.strerror or error}') from None
    except UnicodeDecodeError as error:
        raise ParameterError(f'{path}: not a text (UTF-8) file: {error.reason}') from None
    except SpecialFileError as error:
        raise ParameterError(str(error)) from None
    except yaml.YAMLError as error:
        raise ParameterError(f'{path}: not valid YAML: {" ".join(str(error).split())}') from None


def section_applies(key: str, node: str) -> bool:
    """Whether a parameters-file section key, or a -p rule's node prefix, names the node.

    node is fully qualified ('/ns/name') when the namespace is known: the key is then matched
    as rcl matches it, the leading '/' optional, '*' one name token and '**' any number of
    them; a key without any '/' or wildcard (a -p prefix) is the node's own name in any
    namespace. node is a bare name ('simulator') when the namespace is not known (offline
    tools): then every key whose last token matches it applies.
    """
    key = str(key)
    if key in ('/**', '**'):
        return True
    if not node.startswith('/'):
        return fnmatch.fnmatchcase(node, key.rstrip('/').rsplit('/', 1)[-1])
    if '/' not in key and '*' not in key:
        return key == node.rsplit('/', 1)[-1]
    tokens = [token for token in key.split('/') if token]
    expression = ''.join('(?:/[^/]+)*' if token == '**' else '/[^/]+' if token == '*'
                         else '/' + re.escape(token) for token in tokens)
    return re.fullmatch(expression, node) is not None


def flatten_parameters(values: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    """Return nested parameters under ROS's dotted names: {'a': {'b': 1}} -> {'a.b': 1}."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict):
            flat.update(flatten_parameters(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def near_names(name: str, known: Iterable[str], count: int = 3) -> list[str]:
    """Return the known names closest to a misspelt one, best first (possibly none)."""
    return difflib.get_close_matches(name, list(known), n=count)


def read_ros_parameters(path: str | os.PathLike[str], node: str | None = None
                        ) -> dict[str, Any]:
    """Return the parameters dict of a ROS 2 parameters file.

    node None: the '/**' section, else the first. With a node name: every section that names
    the node ('/**', 'node', '/ns/node', wildcards) merged in file order, as ROS merges them;
    none is a ParameterError listing the sections there are. Nested mappings become dotted
    names, as ROS names them.
    """
    document = _read_yaml(path) or {}
    if not isinstance(document, dict):
        raise ParameterError(f'{path}: expected a mapping of node names, got '
                             f'{excerpt(document)}')
    sections = {key: entry['ros__parameters'] for key, entry in document.items()
                if isinstance(entry, dict) and isinstance(entry.get('ros__parameters'), dict)}
    if node is None:
        for key in ('/**', *sections):
            if key in sections:
                return flatten_parameters(sections[key])
    else:
        chosen = [values for key, values in sections.items() if section_applies(key, node)]
        if chosen:
            merged: dict[str, Any] = {}
            for values in chosen:
                merged.update(flatten_parameters(values))
            return merged
        if sections:
            raise ParameterError(
                f'{path}: no section for the {node} node (sections: '
                f'{", ".join(map(str, sections))}); add "{node}:" or "/**:"')
    raise ParameterError(f'{path}: no "<node>: ros__parameters:" section')


def check_names(names: Iterable[str], known: Collection[str], where: object) -> None:
    """Raise ParameterError naming each name not in known, suggesting the nearest known ones."""
    unknown = [name for name in names if name not in known]
    if not unknown:
        return
    problems = []
    for name in unknown:
        near = near_names(name, known)
        problems.append(excerpt(name) + (f' (did you mean {" or ".join(near)}?)' if near else ''))
    raise ParameterError(f'{where}: unknown parameter(s) {", ".join(problems)}; known: '
                         f'{", ".join(sorted(known))}')


def _ros_number(value: object) -> object:
    """ROS reads 1.5e6 as a double; YAML 1.1 (PyYAML) reads it as a string. Follow ROS."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def load_model_parameters(path: str | os.PathLike[str] | None = None, node: str | None = None,
                          accepted_names: Collection[str] | None = None,
                          **overrides: Any) -> ModelParameters:
    """Return ModelParameters from a params file (default config/params.yaml) and overrides.

    node: read the sections for this node name (see read_ros_parameters). accepted_names: the
    names the file may hold (e.g. all of the node's); any other is a ParameterError naming it.
    Keys that are not model parameters (the node's run settings) are otherwise ignored; the
    overrides are validated like everything else.
    """
    path = Path(path) if path is not None else share_file(os.path.join('config', 'params.yaml'))
    values = read_ros_parameters(path, node)
    if accepted_names is not None:
        check_names(values, accepted_names, path)
    known = ModelParameters().as_dict()
    model = {k: _ros_number(v) for k, v in values.items() if k in known}
    model.update(overrides)
    return ModelParameters.from_mapping(model)
