"""Complete message definitions for MCAP schemas, built exactly as rosbag2 builds them.

rosbag2 (rosbag2_cpp LocalMessageDefinitionSource) stores for a type `pkg/msg/Type` the text of
its .msg file, then for each dependency, depth first in sorted order and each only once: a
newline, a line of 80 '=', a line `MSG: <dependency as written in the field, e.g.
std_msgs/Header>` and that dependency's text. Dependencies are found with rosbag2's regular
expression on field types, so this module finds the same ones (including its quirks). A type
without a .msg file falls back to its .idl file (encoding `ros2idl`, every definition preceded by
the delimiter and `IDL: pkg/msg/Type`); a type name that is not understood gives encoding
`unknown` and an empty text, as in rosbag2.

The .msg files are found through the ament index (share/<pkg>/msg under the prefixes in
AMENT_PREFIX_PATH, then under sys.prefix, where the ROS wheels put them), so no ROS Python
package is needed.
"""

import functools
import importlib
import os
from pathlib import Path
import re
import sys
from typing import Sequence

DELIMITER = '=' * 80 + '\n'

_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$')
# A message type as a topic carries it: ROS package naming (lower case, digits, underscores,
# a letter first) and a CamelCase type name.
_MESSAGE_TYPE_NAME = re.compile(r'^([a-z][a-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)$')
# rosbag2's MSG_FIELD_TYPE_REGEX and IDL_FIELD_TYPE_REGEX, unchanged.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string'))
MAX_DEPTH = 50  # rosbag2's ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH


class DefinitionNotFound(LookupError):
    """No .msg/.idl file for a type under any prefix of the ament index."""


def ament_prefixes() -> list[str]:
    """Return the install prefixes in AMENT_PREFIX_PATH, in order, then this Python's prefix.

    The ros-kilted-* wheels install their share/ (ament index, .msg files) into sys.prefix,
    so a node started from a virtual environment that nobody sourced still finds them.
    """
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    return prefixes


def package_share_directory(package: str, prefixes: Sequence[str] | None = None
                            ) -> Path | None:
    """Return share/<package> of the first prefix whose ament index lists it, or None."""
    for prefix in ament_prefixes() if prefixes is None else prefixes:
        marker = Path(prefix, 'share', 'ament_index', 'resource_index', 'packages', package)
        if marker.is_file():
            return Path(prefix, 'share', package)
    return None


def msg_dependencies(text: str, package: str) -> list[str]:
    """Return the dependency type names of a .msg text as rosbag2 finds them, sorted."""
    dependencies = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        dependencies.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(dependencies)


def idl_dependencies(text: str) -> list[str]:
    return sorted({match.group(1) for match in _IDL_INCLUDE.finditer(text)})


class DefinitionSource:
    """Loads and caches definition files; see full_text()."""

    def __init__(self, prefixes: Sequence[str] | None = None) -> None:
        self._prefixes = prefixes
        # (type name, extension) -> (text, dependencies)
        self._files: dict[tuple[str, str], tuple[str, list[str]]] = {}

    def _load(self, type_name: str, extension: str) -> tuple[str, list[str]]:
        key = (type_name, extension)
        if key not in self._files:
            match = _TYPE_NAME.match(type_name)
            if not match:
                raise ValueError(f'type name {type_name!r} not understood')
            package, name = match.groups()
            share = package_share_directory(package, self._prefixes)
            path = None if share is None else share / 'msg' / f'{name}.{extension}'
            if path is None or not path.is_file():
                raise DefinitionNotFound(f'{type_name}: no {extension} file')
            text = path.read_text(encoding='utf-8')
            dependencies = (msg_dependencies(text, package) if extension == 'msg'
                            else idl_dependencies(text))
            self._files[key] = (text, dependencies)
        return self._files[key]

    def full_text(self, type_name: str) -> tuple[str, str]:
        """Return (encoding, text): the complete definition of a message type.

        encoding is 'ros2msg', 'ros2idl' or 'unknown' (then text is ''), as in rosbag2.
        Raises DefinitionNotFound if neither a .msg nor an .idl file can be found.
        """
        if '/srv/' in type_name or '/action/' in type_name:
            return 'unknown', ''  # services and actions are not recorded as topics here
        try:
            return 'ros2msg', self._append('msg', type_name, set(), MAX_DEPTH, 'MSG')
        except DefinitionNotFound:
            text = self._append('idl', type_name, set(), MAX_DEPTH, 'IDL')
            return 'ros2idl', f'{DELIMITER}IDL: {type_name}\n{text}'
        except ValueError:
            return 'unknown', ''

    def _append(self, extension: str, type_name: str, seen: set[str], depth: int,
                label: str) -> str:
        if depth <= 0:
            raise DefinitionNotFound(f'reached the maximum depth resolving {type_name}')
        text, dependencies = self._load(type_name, extension)
        parts = [text]
        for dependency in dependencies:
            if dependency in seen:
                continue
            seen.add(dependency)
            parts.append(f'\n{DELIMITER}{label}: {dependency}\n')
            parts.append(self._append(extension, dependency, seen, depth - 1, label))
        return ''.join(parts)


def import_message_class(type_name: str) -> type:
    """Return the Python class of a message type 'pkg/msg/Type' from an installed package.

    Type names come from untrusted places (a bag's channels, the topics other processes
    advertise), so nothing is imported on the strength of the name alone: it must have the
    form of a ROS message type, and its package must be an interface package the ament index
    lists, with a share/<pkg>/msg/<Type>.msg or .idl file. Only then is <pkg>.msg imported.
    Raises ImportError saying which condition failed.
    """
    match = _MESSAGE_TYPE_NAME.match(type_name) if isinstance(type_name, str) else None
    if match is None:
        raise ImportError(f'{type_name!r} is not a message type name (pkg/msg/Type)')
    package, name = match.groups()
    share = package_share_directory(package)
    if share is None:
        raise ImportError(f'{type_name}: no package {package!r} in the ament index')
    if not any((share / 'msg' / f'{name}.{extension}').is_file() for extension in ('msg', 'idl')):
        raise ImportError(f'{type_name}: {share}/msg has no {name}.msg or {name}.idl')
    module = importlib.import_module(f'{package}.msg')
    message_class = getattr(module, name, None)
    if not isinstance(message_class, type):
        raise ImportError(f'{type_name}: {package}.msg has no message class {name}')
    return message_class


@functools.lru_cache(maxsize=256)
def _cached_full_text(type_name: str, prefixes: tuple[str, ...]) -> tuple[str, str]:
    return DefinitionSource(list(prefixes)).full_text(type_name)


def full_text(type_name: str) -> tuple[str, str]:
    """Return (encoding, text) of a type's complete definition (via AMENT_PREFIX_PATH)."""
    return _cached_full_text(type_name, tuple(ament_prefixes()))
