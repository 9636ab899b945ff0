"""Read rosbag2 MCAP bags without ROS: a bag directory, a single .mcap, finalised or not.

BagReader gives the topics (type, offered QoS, type hash, message count) and the messages in
receive-time (log time) order across all files, as raw CDR bytes. Each file is read through
mcap_file.McapFile (its summary, or a scan of a file without one: see there); what was cut off
or damaged is reported in `problems`. Only chunks that hold wanted messages are decompressed,
one at a time as the merge reaches them.
"""

import heapq
import os
from pathlib import Path
import re
from typing import Iterable, Iterator, Mapping, Optional

from rotor_impact_sim.bag import mcap_records as rec
from rotor_impact_sim.bag import metadata as bag_metadata
from rotor_impact_sim.bag.mcap_file import BagMessage, ChunkRef, McapFile
from rotor_impact_sim.bag.qos import profiles_from_yaml, QosProfile


class IncompleteBagError(ValueError):
    """A bag that could not be read completely (not finalised, or damaged); says what."""


_FILE_NUMBER = re.compile(r'_(\d+)\.mcap$')

# What a chunk's source gives the merge: (log time [ns], file number, chunk number, position
# in the chunk, message); the sort key comes first, so the tuples order the messages.
_MergeItem = tuple[int, int, int, int, Optional[BagMessage]]


def bag_files(directory: str | os.PathLike[str]) -> list[Path]:
    """List the .mcap files of a bag directory in recording order (by their _<i> number)."""
    files = [p for p in Path(directory).iterdir() if p.suffix == '.mcap' and p.is_file()]

    def order(path: Path) -> tuple[int, str]:
        match = _FILE_NUMBER.search(path.name)
        return (int(match.group(1)) if match else -1, path.name)
    return sorted(files, key=order)


class BagReader:
    """A bag (directory with metadata.yaml and .mcap files, or one .mcap file) to read."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f'{self.path}: no such bag directory or file')
        self.info: Optional[bag_metadata.BagInfo] = None  # from metadata.yaml, if there is one
        if self.path.is_dir():
            metadata_path = self.path / bag_metadata.METADATA_FILE
            if metadata_path.exists():
                self.info = bag_metadata.read_metadata(self.path)
                paths = [self.path / Path(f.path).name for f in self.info.files]
                missing = [str(p) for p in paths if not p.exists()]
                if missing:
                    raise ValueError(f'{self.path}: files in metadata.yaml are missing: '
                                     f'{", ".join(missing)}')
            else:
                paths = bag_files(self.path)
            if not paths:
                raise ValueError(f'{self.path}: no .mcap files in this directory')
        else:
            paths = [self.path]
        self.files: list[McapFile] = []
        try:
            for file_path in paths:
                self.files.append(McapFile(file_path))
        except (OSError, ValueError):
            self.close()
            raise
        self.topics = self._topics()

    def close(self) -> None:
        for mcap_file in self.files:
            mcap_file.close()

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, *exception: object) -> None:
        self.close()

    @property
    def problems(self) -> list[str]:
        return [problem for f in self.files for problem in f.problems]

    def check_complete(self) -> None:
        """Raise IncompleteBagError unless every file is finalised and was read without problems.

        Call it after reading the messages: a damaged chunk is found when it is decompressed.
        """
        unfinalised = [f.path.name for f in self.files if not f.finalised]
        if unfinalised:
            raise IncompleteBagError(
                f'{self.path}: the bag is incomplete: {", ".join(unfinalised)} not finalised '
                f'(no valid summary: the recorder did not close it)'
                + ''.join(f'; {p}' for p in self.problems)
                + f'; `rotor-impact-bag-repair {self.path}` finalises what is readable')
        if self.problems:
            raise IncompleteBagError(f'{self.path}: the bag is damaged: '
                                     + '; '.join(self.problems))

    @property
    def finalised(self) -> bool:
        """Tell whether every file has a valid summary (the recorder closed it)."""
        return all(f.finalised for f in self.files)

    @property
    def message_count(self) -> int:
        return sum(f.statistics.message_count for f in self.files)

    def _topics(self) -> dict[str, bag_metadata.TopicInfo]:
        """Map name -> TopicInfo, counts from the files (metadata.yaml for the rest)."""
        known = {t.name: t for t in self.info.topics} if self.info else {}
        topics: dict[str, bag_metadata.TopicInfo] = {}
        for mcap_file in self.files:
            counts = mcap_file.statistics.channel_message_counts
            for channel in mcap_file.channels.values():
                topic = topics.get(channel.topic)
                if topic is None:
                    recorded = known.get(channel.topic)
                    if recorded is not None:
                        qos, type_hash = (recorded.offered_qos_profiles,
                                          recorded.type_description_hash)
                    else:
                        qos = channel_qos(channel)
                        type_hash = channel.metadata.get('topic_type_hash', '')
                    topic = topics[channel.topic] = bag_metadata.TopicInfo(
                        name=channel.topic, type_name=mcap_file.type_of_channel(channel),
                        offered_qos_profiles=qos, type_description_hash=type_hash,
                        serialization_format=channel.message_encoding, message_count=0)
                topic.message_count += counts.get(channel.channel_id, 0)
        for name, recorded in known.items():  # topics that never got a message in any file
            if name not in topics:
                topics[name] = bag_metadata.TopicInfo(
                    recorded.name, recorded.type_name, recorded.offered_qos_profiles,
                    recorded.type_description_hash, recorded.serialization_format, 0)
        return topics

    @property
    def start_time(self) -> Optional[int]:
        starts = [f.statistics.message_start_time for f in self.files
                  if f.statistics.message_count]
        return min(starts) if starts else None

    @property
    def end_time(self) -> Optional[int]:
        ends = [f.statistics.message_end_time for f in self.files if f.statistics.message_count]
        return max(ends) if ends else None

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
        """Iterate BagMessage in log-time order (ties: recording order); topics: names or None.

        Chunks are merged lazily: each chunk is decompressed when the merge reaches its start
        time, so memory holds only the chunks that overlap in time.
        """
        wanted = None if topics is None else set(topics)
        sources: list[Iterator[_MergeItem]] = []
        for file_number, mcap_file in enumerate(self.files):
            channel_topics = {channel_id: topic
                              for channel_id, topic in mcap_file.topic_of_channels().items()
                              if wanted is None or topic in wanted}
            if not channel_topics:
                continue
            for chunk_number, chunk in enumerate(mcap_file.chunks):
                sources.append(_chunk_source(mcap_file, chunk, channel_topics, file_number,
                                             chunk_number))
        for *_, message in heapq.merge(*sources):
            if message is not None:
                yield message


def _chunk_source(mcap_file: McapFile, chunk: ChunkRef, channel_topics: Mapping[int, str],
                  file_number: int, chunk_number: int) -> Iterator[_MergeItem]:
    # The first item (the chunk's start time, no message) lets heapq.merge order the chunks
    # without decompressing any of them until its turn comes.
    yield chunk.message_start_time, file_number, chunk_number, -1, None
    try:
        messages = mcap_file.chunk_messages(chunk, channel_topics)
    except rec.McapFormatError as error:
        # A damaged chunk in an otherwise readable file: skip it, say so, read on.
        mcap_file.problems.append(f'{mcap_file.path.name}: chunk at byte '
                                  f'{chunk.content_start - rec.RECORD_PREFIX.size} skipped '
                                  f'({error})')
        return
    for log_time, position, message in messages:
        yield log_time, file_number, chunk_number, position, message


def channel_qos(channel: rec.Channel) -> list[QosProfile]:
    """Parse an MCAP channel's offered_qos_profiles metadata ([] if unreadable)."""
    try:
        return profiles_from_yaml(channel.metadata.get('offered_qos_profiles', ''))
    except ValueError:
        return []
