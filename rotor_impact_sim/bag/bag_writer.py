"""Write a rosbag2 bag directory: `<name>_<i>.mcap` files and metadata.yaml.

ROS-free: the caller hands over serialized (CDR) messages with their times. The layout is
rosbag2's: directory <name>/ with <name>_0.mcap, <name>_1.mcap, ... (a new file when the
current one reaches max_file_size bytes or spans max_file_duration ns of receive time), each a
complete MCAP file (profile `ros2`) with one schema per message type (encoding `ros2msg`, the
complete definition), one channel per topic (message encoding `cdr`, metadata
`offered_qos_profiles` and `topic_type_hash`), a `rosbag2` metadata record and a summary with
statistics; metadata.yaml (version 9) is written when the bag is closed. Never overwrites: the
directory must not exist and is created exclusively.

A full disk: the bag keeps a reserve file (RESERVE_FILE, allocated space for what closing the
bag still has to write: summary, metadata record, metadata.yaml; grown as the summary grows).
When a write fails for lack of space, or the reserve cannot grow, the reserve is deleted and
the bag closed into the space it frees, so a full disk still ends in a finalised bag holding
every complete chunk. The error is raised after that (BagWriteError).
"""

from dataclasses import dataclass
import errno
import importlib.metadata
import os
from pathlib import Path
import re
import time
from typing import Iterable, Mapping

from rotor_impact_sim.bag import message_definitions
from rotor_impact_sim.bag import metadata as bag_metadata
from rotor_impact_sim.bag.mcap_writer import (BagWriteError, DEFAULT_CHUNK_SIZE,
                                              McapFileWriter, NO_SPACE_ERRORS)
from rotor_impact_sim.bag.qos import format_profiles_yaml, QosProfile

PROFILE = 'ros2'
MESSAGE_ENCODING = 'cdr'
RESERVE_FILE = '.closing_reserve'  # hidden: rosbag2 tools read only the files metadata lists
MIN_RESERVE = 256 * 1024  # bytes
RESERVE_PER_TOPIC = 8 * 1024  # bytes of metadata.yaml and rosbag2 metadata record per topic


class BagPathError(ValueError):
    """The output path cannot be used for a new bag; the message says why."""


DEFAULT_BAG_PREFIX = 'rotor_impact_sim'
_ROS_WHEEL = re.compile(r'^ros-([a-z]+)-rclpy$')  # the pip-installed rclpy of a distribution


def running_ros_distro() -> str:
    """Return the ROS distribution in use, as rosbag2 writes it into metadata.yaml.

    ROS_DISTRO, which a ROS installation's setup script sets; on a pip-only machine nothing
    sets it, and the distribution is the one the installed rclpy wheel was built for
    (ros-kilted-rclpy: 'kilted'); '' if neither says.
    """
    if os.environ.get('ROS_DISTRO'):
        return os.environ['ROS_DISTRO']
    for distribution in importlib.metadata.distributions():
        match = _ROS_WHEEL.match(distribution.name or '')
        if match:
            return match.group(1)
    return ''


def default_bag_directory(namespace: str = '/', now: float | None = None) -> Path:
    """Return a new bag directory's name in the working directory: prefix, namespace, time.

    `rotor_impact_sim[_<namespace>]_YYYY_MM_DD-HH_MM_SS`, with `_2`, `_3`, ... added if that
    exists already, so that twins started in the same second, in one namespace or in several,
    each get a bag of their own.
    """
    parts = [DEFAULT_BAG_PREFIX] + [part for part in namespace.split('/') if part]
    base = '_'.join(parts) + time.strftime('_%Y_%m_%d-%H_%M_%S', time.localtime(now))
    name, count = base, 1
    while os.path.lexists(name):
        count += 1
        name = f'{base}_{count}'
    return Path(name)


def validate_output_directory(path: str | os.PathLike[str] | None) -> Path:
    """Return the absolute Path for a new bag directory, or raise BagPathError.

    The path must not exist (a bag is never overwritten or added to), its name must be usable
    as a file name prefix, and its parent must be an existing, writable directory.
    """
    text = os.fspath(path).strip() if path is not None else ''
    if not text:
        raise BagPathError('output path is empty')
    if '\x00' in text:
        raise BagPathError('output path contains a NUL character')
    directory = Path(text).expanduser().absolute()
    if directory.name in ('', '.', '..'):
        raise BagPathError(f'output path {text!r} does not name a directory to create')
    if os.path.lexists(directory):
        kind = 'directory' if directory.is_dir() else 'file'
        raise BagPathError(f'{directory} already exists (a {kind}); the recorder never '
                           'overwrites or adds to a bag: choose a new output path')
    parent = directory.parent
    if not parent.is_dir():
        raise BagPathError(f'parent directory {parent} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BagPathError(f'parent directory {parent} is not writable')
    return directory


@dataclass
class _Topic:
    info: bag_metadata.TopicInfo
    channel_id: int
    schema_encoding: str
    schema_text: str


class BagWriter:
    """A bag being recorded. Use add_topic(), write(), flush(), close().

    compression: 'none', 'zstd' or 'lz4' MCAP chunk compression. max_file_size [bytes] and
    max_file_duration [ns] split the bag into several files (0 = no limit). min_free_space
    [bytes]: the file system must have this much free, or the bag is not created
    (BagPathError) and, once recording, check_free_space() fails.
    """

    # The file being written, the log time [ns] of its first message, its schemas' ids.
    _file: McapFileWriter
    _file_first_time: int | None
    _file_schemas: set[int]

    def __init__(self, directory: str | os.PathLike[str], compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE, max_file_size: int = 0,
                 max_file_duration: int = 0, ros_distro: str | None = None,
                 custom_data: Mapping[str, str] | None = None,
                 min_free_space: int = 0) -> None:
        if compression not in ('none', '', 'zstd', 'lz4'):
            raise ValueError(f'unknown compression {compression!r}; use none, zstd or lz4')
        if int(max_file_size) < 0 or int(max_file_duration) < 0:
            raise ValueError('split limits must be >= 0 (0 = no limit)')
        if int(chunk_size) <= 0:
            raise ValueError('chunk_size must be > 0 bytes')
        self.directory = validate_output_directory(directory)
        self.min_free_space = int(min_free_space)
        free = _free_space(self.directory.parent)
        if free < self.min_free_space:
            raise BagPathError(f'{self.directory}: '
                               f'{_too_little(free, self.directory.parent, self.min_free_space)};'
                               ' nothing was created')
        self.name = self.directory.name
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.max_file_size = int(max_file_size)
        self.max_file_duration = int(max_file_duration)
        self.ros_distro = running_ros_distro() if ros_distro is None else ros_distro
        self.custom_data = dict(custom_data or {})
        try:
            os.mkdir(self.directory)  # exclusive: fails if it appeared meanwhile
        except FileExistsError:
            raise BagPathError(f'{self.directory} already exists; the recorder never '
                               'overwrites a bag') from None
        except OSError as error:
            raise BagPathError(f'cannot create {self.directory}: {error.strerror}') from None
        self._topics: dict[str, _Topic] = {}  # by name
        self._schema_ids: dict[str, int] = {}  # type -> schema id (the same in every file)
        # (FileInfo, {channel id: count}) of each file closed
        self._closed_files: list[tuple[bag_metadata.FileInfo, dict[int, int]]] = []
        self.closed = False
        self.failed: BagWriteError | None = None
        self._reserve_path = self.directory / RESERVE_FILE
        self._reserve_size = 0
        self._open_file()
        try:
            self._ensure_reserve()
        except BagWriteError as error:
            self._remove_new_bag()
            raise BagPathError(f'{self.directory}: {error.strerror}') from None

    # --- topics and messages ------------------------------------------------------------
    def add_topic(self, name: str, type_name: str,
                  offered_qos_profiles: Iterable[QosProfile] = (),
                  type_description_hash: str = '',
                  definition: tuple[str, str] | None = None) -> int:
        """Start a topic; returns its id for write(). definition: (encoding, text) or None.

        Without a definition it is looked up in the ament index (message_definitions).
        """
        if name in self._topics:
            return self._topics[name].channel_id
        if definition is None:
            try:
                definition = message_definitions.full_text(type_name)
            except message_definitions.DefinitionNotFound:
                definition = ('unknown', '')
        encoding, text = definition
        info = bag_metadata.TopicInfo(name=name, type_name=type_name,
                                      offered_qos_profiles=list(offered_qos_profiles),
                                      type_description_hash=type_description_hash or '',
                                      serialization_format=MESSAGE_ENCODING)
        if type_name not in self._schema_ids:
            self._schema_ids[type_name] = len(self._schema_ids) + 1
        topic = _Topic(info, len(self._topics) + 1, encoding, text)
        self._topics[name] = topic
        self._register(self._file, topic, new_schema=self._schema_ids[type_name] not in
                       self._file_schemas)
        return topic.channel_id

    def _register(self, writer: McapFileWriter, topic: _Topic, new_schema: bool) -> None:
        schema_id = self._schema_ids[topic.info.type_name]
        if new_schema:
            writer.add_schema(schema_id, topic.info.type_name, topic.schema_encoding,
                              topic.schema_text.encode('utf-8'))
            self._file_schemas.add(schema_id)
        writer.add_channel(topic.channel_id, schema_id, topic.info.name, MESSAGE_ENCODING, {
            'offered_qos_profiles': format_profiles_yaml(topic.info.offered_qos_profiles),
            'topic_type_hash': topic.info.type_description_hash,
        })

    def write(self, topic_id: int, log_time: int, publish_time: int,
              data: bytes | bytearray | memoryview, sequence: int = 0) -> None:
        """Add one serialized message (times in ns since the epoch); may split the bag."""
        try:
            if self._split_due(log_time):
                self.split()
            if self._file_first_time is None:
                self._file_first_time = log_time
            self._file.add_message(topic_id, log_time, publish_time, data, sequence)
        except BagWriteError:
            self._release_reserve()
            raise

    def _split_due(self, log_time: int) -> bool:
        if self._file_first_time is None:
            return False  # never split off a file without messages
        if self.max_file_size and self._file.size >= self.max_file_size:
            return True
        return bool(self.max_file_duration
                    and log_time - self._file_first_time >= self.max_file_duration)

    def flush(self) -> None:
        """Put every buffered message into the file (see McapFileWriter.flush)."""
        try:
            self._file.flush()
            self._ensure_reserve()
        except BagWriteError:
            self._release_reserve()
            raise

    # --- the closing reserve --------------------------------------------------------------
    def _ensure_reserve(self) -> None:
        """Grow the reserve file to cover closing the bag; BagWriteError if no space."""
        needed = (MIN_RESERVE + 2 * self._file.summary_size_estimate()
                  + RESERVE_PER_TOPIC * (len(self._topics) + 1))
        if needed <= self._reserve_size:
            return
        needed *= 2  # grow in steps, not at every flush
        try:
            descriptor = os.open(self._reserve_path, os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC,
                                 0o600)
            try:
                _allocate(descriptor, self._reserve_size, needed)
            finally:
                os.close(descriptor)
        except OSError as error:
            if error.errno in NO_SPACE_ERRORS:
                raise BagWriteError(error.errno, f'disk full: no room left next to '
                                    f'{self._file.path} ({error.strerror})') from error
            raise BagWriteError(error.errno, f'cannot allocate {self._reserve_path}: '
                                f'{error.strerror}') from error
        self._reserve_size = needed

    def _release_reserve(self) -> None:
        """Delete the reserve: its space is what closing the bag writes into."""
        self._reserve_size = 0
        try:
            os.unlink(self._reserve_path)
        except FileNotFoundError:
            pass
        except OSError:
            pass  # close() then just has less room

    @property
    def file_path(self) -> Path:
        return Path(self._file.path)

    @property
    def file_paths(self) -> list[Path]:
        return [self.directory / f.path for f, _ in self._closed_files] + [self.file_path]

    def free_space(self) -> int:
        """Bytes available to this process on the bag's file system.

        Raises BagWriteError if the bag directory is gone (removed while recording): what is
        written after that is lost, and the recording must stop saying so.
        """
        try:
            return _free_space(self.directory)
        except OSError as error:
            raise BagWriteError(error.errno, f'the bag directory {self.directory} is gone '
                                f'({error.strerror}): it was removed while recording') from None

    def check_free_space(self) -> None:
        """Raise BagWriteError (ENOSPC) if the file system has less than min_free_space left."""
        free = self.free_space()
        if free < self.min_free_space:
            raise BagWriteError(errno.ENOSPC, 'disk nearly full: '
                                + _too_little(free, self.directory, self.min_free_space))

    # --- files --------------------------------------------------------------------------
    def _open_file(self) -> None:
        path = self.directory / f'{self.name}_{len(self._closed_files)}.mcap'
        self._file = McapFileWriter(path, compression=self.compression,
                                    chunk_size=self.chunk_size, profile=PROFILE)
        self._file_first_time = None
        self._file_schemas = set()
        for topic in self._topics.values():
            schema_id = self._schema_ids[topic.info.type_name]
            self._register(self._file, topic, new_schema=schema_id not in self._file_schemas)

    def split(self) -> None:
        """Close the current file and continue in the next one."""
        self._close_file()
        self._open_file()
        self._ensure_reserve()

    def _close_file(self) -> None:
        """Finalise the current file: its `rosbag2` metadata record, summary and footer.

        If the summary does not fit (a full disk), the reserve is given up for it: a file is
        never left unfinalised while the reserve still holds room.
        """
        writer = self._file
        if writer.closed:
            return  # a failed split already closed it
        try:
            writer.flush()
            info = self.info(current=writer)
            writer.add_metadata('rosbag2', {
                'serialized_metadata': bag_metadata.serialized_metadata(info)})
        except BagWriteError:
            pass  # close() reports it after trying to write the summary
        try:
            try:
                writer.close()
            except BagWriteError:
                if writer.closed or not self._reserve_size:
                    raise
                self._release_reserve()
                writer.close()  # raises the first error again, now with the file finalised
        finally:
            if not writer.closed:
                writer.abort()  # no room even so: cut at its last chunk, for repair
            self._closed_files.append((bag_metadata.file_info(writer.path, writer.statistics),
                                       dict(writer.statistics.channel_message_counts)))

    def info(self, current: McapFileWriter | None = None) -> bag_metadata.BagInfo:
        """Describe what is in the files (closed ones and, if given, the current writer)."""
        files = [f for f, _ in self._closed_files]
        counts: dict[int, int] = {}
        for _, channel_counts in self._closed_files:
            for channel_id, count in channel_counts.items():
                counts[channel_id] = counts.get(channel_id, 0) + count
        if current is not None:
            files = files + [bag_metadata.file_info(current.path, current.statistics)]
            for channel_id, count in current.statistics.channel_message_counts.items():
                counts[channel_id] = counts.get(channel_id, 0) + count
        topics = []
        for topic in self._topics.values():
            info = topic.info
            info.message_count = counts.get(topic.channel_id, 0)
            topics.append(info)
        return bag_metadata.BagInfo(topics=topics, files=files, ros_distro=self.ros_distro,
                                    custom_data=self.custom_data)

    @property
    def message_count(self) -> int:
        """Messages in the bag so far, including those still buffered."""
        closed = sum(f.message_count for f, _ in self._closed_files)
        if self._file.closed:
            return closed
        return closed + self._file.statistics.message_count + self._file.buffered_messages

    @property
    def lost_messages(self) -> int:
        """Messages a failed write could not save."""
        return self._file.lost_messages

    def close(self) -> bag_metadata.BagInfo:
        """Finalise the last file and write metadata.yaml; returns the BagInfo.

        On a failed write (a full disk) the last file is still closed as far as possible and
        metadata.yaml written for what the files hold; the BagWriteError is raised after that.
        """
        if self.closed:
            return self.info()
        error: BagWriteError | None = None
        self._release_reserve()
        try:
            self._close_file()
        except BagWriteError as close_error:
            error = close_error
        info = self.info()
        try:
            bag_metadata.write_metadata(self.directory, info)
        except OSError as metadata_error:
            error = error or BagWriteError(
                metadata_error.errno, f'cannot write {self.directory / "metadata.yaml"}: '
                f'{metadata_error.strerror}')
        self.closed = True
        if error is not None:
            self.failed = error
            raise error
        return info

    def _remove_new_bag(self) -> None:
        """Undo creating the bag (only its own files) when it cannot even start."""
        self._file.abort()
        for path in (self._file.path, self._reserve_path,
                     self.directory / bag_metadata.METADATA_FILE):
            try:
                os.unlink(path)
            except OSError:
                pass
        try:
            os.rmdir(self.directory)
        except OSError:
            pass
        self.closed = True

    def close_after_failure(self) -> None:
        """close(), swallowing its error: for cleaning up after another error."""
        try:
            self.close()
        except BagWriteError:
            pass


def _free_space(path: str | os.PathLike[str]) -> int:
    """Bytes available to this process on the file system of path."""
    status = os.statvfs(path)
    return status.f_bavail * status.f_frsize


def _too_little(free: int, path: str | os.PathLike[str], min_free_space: int) -> str:
    return (f'{free} bytes free on the file system of {path}, less than min_free_space = '
            f'{min_free_space}')


def _allocate(descriptor: int, start: int, end: int) -> None:
    """Give the file real disk blocks from start to end (not a sparse hole)."""
    try:
        os.posix_fallocate(descriptor, start, end - start)
        return
    except OSError as error:
        if error.errno in NO_SPACE_ERRORS:
            raise
    # File systems without fallocate: write zeros (which is what allocates on them).
    os.lseek(descriptor, start, os.SEEK_SET)
    block = bytes(min(end - start, 1 << 20))
    position = start
    while position < end:
        position += os.write(descriptor, block[:end - position])
