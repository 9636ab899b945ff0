"""metadata.yaml of a rosbag2 bag directory (rosbag2_bagfile_information, version 9).

Keys, their order and value forms follow rosbag2_storage's YAML encoder (yaml.hpp):
durations as {nanoseconds}, times as {nanoseconds_since_epoch}, offered_qos_profiles as a YAML
sequence (version 9), an empty custom_data as `~`. An empty bag has starting_time
2**63 - 1 ns, as rosbag2 writes it. The same document without the top-level key is what
rosbag2 stores in each MCAP file's `rosbag2` metadata record (`serialized_metadata`).
"""

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any

from rotor_impact_sim.bag.mcap_records import Statistics
from rotor_impact_sim.bag.qos import profiles_from_yaml, QosProfile
from rotor_impact_sim.core.config import load_yaml, read_yaml_file, SpecialFileError
from rotor_impact_sim.core.text import excerpt
import yaml

VERSION = 9
ROOT_KEY = 'rosbag2_bagfile_information'
METADATA_FILE = 'metadata.yaml'
STORAGE_IDENTIFIER = 'mcap'
NO_START_TIME = 2 ** 63 - 1  # what rosbag2 writes as starting_time of a bag without messages


@dataclass
class TopicInfo:
    """One topic of a bag: what topics_with_message_count holds."""

    name: str
    type_name: str  # pkg/msg/Type (`type` in metadata.yaml)
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ''
    serialization_format: str = 'cdr'
    message_count: int = 0


@dataclass
class FileInfo:
    """One storage file of a bag (entries of `files`)."""

    path: str
    starting_time: int  # ns since the epoch (NO_START_TIME if it holds no messages)
    duration: int  # ns
    message_count: int


@dataclass
class BagInfo:
    """Everything metadata.yaml says about a bag."""

    topics: list[TopicInfo]  # in the order the recorder started recording them
    files: list[FileInfo]  # in recording order
    ros_distro: str = ''
    custom_data: dict[str, str] = field(default_factory=dict)
    compression_format: str = ''  # rosbag2 file/message compression; MCAP chunks are not it
    compression_mode: str = ''
    version: int = VERSION
    storage_identifier: str = STORAGE_IDENTIFIER

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def starting_time(self) -> int:
        starts = [f.starting_time for f in self.files if f.message_count]
        return min(starts) if starts else NO_START_TIME

    @property
    def duration(self) -> int:
        spans = [(f.starting_time, f.starting_time + f.duration)
                 for f in self.files if f.message_count]
        if not spans:
            return 0
        return max(end for _, end in spans) - min(start for start, _ in spans)


def file_info(path: str | os.PathLike[str], statistics: Statistics) -> FileInfo:
    """Describe a storage file from its MCAP statistics (relative path = the file name)."""
    if statistics.message_count:
        start = statistics.message_start_time
        duration = statistics.message_end_time - start
    else:
        start, duration = NO_START_TIME, 0
    return FileInfo(Path(path).name, start, duration, statistics.message_count)


def bag_document(info: BagInfo) -> dict[str, Any]:
    """Return the bag information as rosbag2 encodes it (without the top-level key)."""
    return {
        'version': info.version,
        'storage_identifier': info.storage_identifier,
        'duration': {'nanoseconds': info.duration},
        'starting_time': {'nanoseconds_since_epoch': info.starting_time},
        'message_count': info.message_count,
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': topic.name,
                'type': topic.type_name,
                'serialization_format': topic.serialization_format,
                'offered_qos_profiles': [p.as_dict() for p in topic.offered_qos_profiles],
                'type_description_hash': topic.type_description_hash,
            },
            'message_count': topic.message_count,
        } for topic in info.topics],
        'compression_format': info.compression_format,
        'compression_mode': info.compression_mode,
        'relative_file_paths': [f.path for f in info.files],
        'files': [{
            'path': f.path,
            'starting_time': {'nanoseconds_since_epoch': f.starting_time},
            'duration': {'nanoseconds': f.duration},
            'message_count': f.message_count,
        } for f in info.files],
        'custom_data': dict(info.custom_data) or None,
        'ros_distro': info.ros_distro,
    }


class _Dumper(yaml.SafeDumper):
    """Block style with sequences indented under their key, as yaml-cpp writes them."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)


def _represent_none(dumper: yaml.SafeDumper, _: None) -> yaml.ScalarNode:
    return dumper.represent_scalar('tag:yaml.org,2002:null', '~')


_Dumper.add_representer(type(None), _represent_none)


def dump_yaml(document: object) -> str:
    return yaml.dump(document, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=4096)


def serialized_metadata(info: BagInfo) -> str:
    """Return the `serialized_metadata` text of an MCAP file's `rosbag2` metadata record."""
    return dump_yaml(bag_document(info))


def load_serialized_metadata(text: str) -> dict[Any, Any]:
    """Parse the `serialized_metadata` of a `rosbag2` metadata record; ValueError if invalid."""
    try:
        document = load_yaml(text)
    except yaml.YAMLError as error:
        # PyYAML's messages span lines (with a caret drawing); one line reads better in a report.
        raise ValueError('serialized_metadata is not valid YAML: '
                         + ' '.join(str(error).split())) from None
    if not isinstance(document, dict):
        raise ValueError('serialized_metadata is not a YAML mapping')
    return document


def write_metadata(directory: str | os.PathLike[str], info: BagInfo) -> None:
    """Write directory/metadata.yaml atomically (a temporary file renamed over it)."""
    directory = Path(directory)
    text = dump_yaml({ROOT_KEY: bag_document(info)})
    temporary = directory / f'.{METADATA_FILE}.tmp'
    with open(temporary, 'w', encoding='utf-8') as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, directory / METADATA_FILE)
    _fsync_directory(directory)


def _fsync_directory(directory: Path) -> None:
    try:
        descriptor = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def read_metadata(directory: str | os.PathLike[str]) -> BagInfo:
    """Read directory/metadata.yaml into a BagInfo; ValueError naming the problem."""
    path = Path(directory) / METADATA_FILE
    try:
        document = read_yaml_file(path)
        data = document[ROOT_KEY]
        topics = [TopicInfo(
            name=_text(entry['topic_metadata']['name'], 'name'),
            type_name=_text(entry['topic_metadata']['type'], 'type'),
            offered_qos_profiles=profiles_from_yaml(
                entry['topic_metadata'].get('offered_qos_profiles')),
            type_description_hash=entry['topic_metadata'].get('type_description_hash', ''),
            serialization_format=entry['topic_metadata'].get('serialization_format', 'cdr'),
            message_count=int(entry.get('message_count', 0)),
        ) for entry in data.get('topics_with_message_count') or []]
        files = [FileInfo(
            path=_text(entry['path'], 'path'),
            starting_time=int(entry['starting_time']['nanoseconds_since_epoch']),
            duration=int(entry['duration']['nanoseconds']),
            message_count=int(entry['message_count']),
        ) for entry in data.get('files') or []]
        if not files:  # before version 5 only relative_file_paths existed
            files = [FileInfo(_text(p, 'path'), NO_START_TIME, 0, 0)
                     for p in data['relative_file_paths']]
        return BagInfo(topics=topics, files=files, ros_distro=data.get('ros_distro') or '',
                       custom_data=data.get('custom_data') or {},
                       compression_format=data.get('compression_format') or '',
                       compression_mode=data.get('compression_mode') or '',
                       version=int(data['version']),
                       storage_identifier=data.get('storage_identifier', ''))
    except SpecialFileError as error:
        raise ValueError(str(error)) from None
    # Any shape of document can be read, so every failure of its structure is caught here:
    # a mapping where a list was expected (AttributeError), .inf as a count (OverflowError).
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError,
            OverflowError) as error:
        # One line: PyYAML's messages span lines (with a caret drawing).
        reason = ' '.join(str(error).split()) or type(error).__name__
        raise ValueError(f'{path}: not a valid rosbag2 metadata.yaml ({reason})') from None


def _text(value: object, key: str) -> str:
    """Return value if it is a string; TypeError naming key if not (names, paths are text)."""
    if not isinstance(value, str):
        raise TypeError(f'{key} must be text, got {excerpt(value)}')
    return value
