"""Finding and reading the package's files: config/params.yaml and friends, without ROS.

The same YAML the simulator node loads (`/**: ros__parameters: ...`) gives the offline tools
their defaults, so a parameter changed there changes both.
"""

import difflib
import fnmatch
import os
from pathlib import Path
import re
import sys
from typing import Collection, Iterable

import yaml

from .parameters import ModelParameters, ParameterError

PACKAGE = 'rotor_impact_sim'


def share_file(relative):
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


def _read_yaml(path):
    """Return a YAML document; ParameterError naming the file and the problem if unreadable."""
    try:
        with open(path, encoding='utf-8') as stream:
            return yaml.safe_load(stream)
    except FileNotFoundError:
        raise FileNotFoundError(f'{path}: no such parameters file') from None
    except OSError as error:
        raise ParameterError(f'{path}: cannot read: {error.strerror or error}') from None
    except UnicodeDecodeError as error:
        raise ParameterError(f'{path}: not a text (UTF-8) file: {error.reason}') from None
    except yaml.YAMLError as error:
        raise ParameterError(f'{path}: not valid YAML: {error}') from None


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


def flatten_parameters(values: dict, prefix: str = '') -> dict:
    """Return nested parameters under ROS's dotted names: {'a': {'b': 1}} -> {'a.b': 1}."""
    flat = {}
    for key, value in values.items():
        if isinstance(value, dict):
            flat.update(flatten_parameters(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def near_names(name: str, known: Iterable[str], count: int = 3) -> list:
    """Return the known names closest to a misspelt one, best first (possibly none)."""
    return difflib.get_close_matches(name, list(known), n=count)


def read_ros_parameters(path: Path, node: str | None = None) -> dict:
    """Return the parameters dict of a ROS 2 parameters file.

    node None: the '/**' section, else the first. With a node name: every section that names
    the node ('/**', 'node', '/ns/node', wildcards) merged in file order, as ROS merges them;
    none is a ParameterError listing the sections there are. Nested mappings become dotted
    names, as ROS names them.
    """
    document = _read_yaml(path) or {}
    if not isinstance(document, dict):
        raise ParameterError(f'{path}: expected a mapping of node names, got {document!r}')
    sections = {key: entry['ros__parameters'] for key, entry in document.items()
                if isinstance(entry, dict) and isinstance(entry.get('ros__parameters'), dict)}
    if node is None:
        for key in ('/**', *sections):
            if key in sections:
                return flatten_parameters(sections[key])
    else:
        chosen = [values for key, values in sections.items() if section_applies(key, node)]
        if chosen:
            merged = {}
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
        problems.append(f'{name!r}' + (f' (did you mean {" or ".join(near)}?)' if near else ''))
    raise ParameterError(f'{where}: unknown parameter(s) {", ".join(problems)}; known: '
                         f'{", ".join(sorted(known))}')


def _ros_number(value):
    """ROS reads 1.5e6 as a double; YAML 1.1 (PyYAML) reads it as a string. Follow ROS."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def load_model_parameters(path=None, node=None, accepted_names=None, **overrides):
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
