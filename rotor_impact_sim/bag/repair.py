"""Repair a bag whose recorder was killed: finalise its MCAP files and write metadata.yaml.

    rotor-impact-bag-repair BAG            # a bag directory or a single .mcap file
    rotor-impact-bag-repair --check BAG    # report only; exit code 1 if it needs repair

A killed recorder leaves its last file without a summary, possibly ending in a partly written
chunk, and the bag without metadata.yaml. Repair works in place and keeps every complete chunk
byte for byte: it cuts the file after its last complete chunk (only an incomplete record, which
no reader could use, is dropped), rebuilds that chunk's message indexes, and appends a `rosbag2`
metadata record, the data end record, the summary (schemas, channels, statistics, chunk and
metadata indexes) and the footer. Finalised files whose chunks all check out (see below) are
left untouched. Then metadata.yaml is written for what the files hold.

A file damaged in the middle (bytes that are not a valid record, such as a chunk with a wrong
length or CRC, followed by more data) is read past: the scan resumes at the next chunk that
checks out by its own lengths and CRC. Such a file is left untouched unless --force is given;
with --force it is finalised around the damage: the damaged bytes stay where they are, not
indexed, and every valid chunk before and after them is indexed, so nothing a reader can read
is lost. Damaged bytes that no valid chunk follows are cut only with --force.

A finalised file is checked too: every chunk is decompressed and its CRC verified, and its
index compared with what it holds. A finalised file with a damaged chunk (or an index that
disagrees with its chunk) is left untouched unless --force is given; with --force a readable
copy is written in its place from the good chunks (their bytes and message indexes as they
were, the damaged ones left in place but not indexed, every chunk indexed by its messages'
times), and the original file is kept as it was, renamed to `<file>.damaged`.

A scan indexes each chunk by its messages' own log times: a chunk header whose times disagree
with its messages (the times lie outside the CRC) is said, and not written into the summary.
"""

import argparse
from dataclasses import dataclass
import os
from pathlib import Path
import sys
from typing import Sequence
import zlib

from rotor_impact_sim.bag import mcap_records as rec
from rotor_impact_sim.bag import metadata as bag_metadata
from rotor_impact_sim.bag.bag_writer import RESERVE_FILE
from rotor_impact_sim.bag.mcap_file import ChunkRef, McapFile
from rotor_impact_sim.bag.reader import bag_files, channel_qos
from rotor_impact_sim.core.command_line import entry_point
from rotor_impact_sim.core.config import check_regular_file

_CRC_BLOCK = 16 * 1024 * 1024
_COPY_BLOCK = 16 * 1024 * 1024
DAMAGED_SUFFIX = '.damaged'  # added to the name of a finalised file replaced by a good copy


class RepairError(RuntimeError):
    """A file that cannot be repaired safely; the message says why."""


@dataclass
class FileReport:
    path: Path
    finalised_before: bool
    messages: int
    damaged_bytes: int = 0  # damaged bytes in the middle, kept in place (not indexed)
    problem: str = ''
    repaired: bool = False
    tail: str = ''  # what the repair does with the bytes after the last chunk it keeps
    notes: tuple[str, ...] = ()  # what else the repair corrects (chunk times), one text each
    # A finalised file to be replaced by a copy of its good chunks: the byte offsets of the
    # chunks left out.
    rewrite: tuple[int, ...] | None = None

    @property
    def needs_repair(self) -> bool:
        """Tell whether the file is not finalised, or is to be rewritten without bad chunks."""
        return not self.finalised_before or self.rewrite is not None

    def describe(self) -> str:
        """Say in one line what was (or would be) done to the file."""
        if self.problem:
            return f'{self.path.name}: NOT repaired: {self.problem}'
        notes = ''.join(f'; {note}' for note in self.notes)
        if self.rewrite is not None:
            verb = 'rewritten' if self.repaired else 'needs a rewrite'
            count = len(self.rewrite)
            left_out = (f', {count} damaged chunk{"s" if count > 1 else ""} (at byte '
                        f'{", ".join(str(c) for c in self.rewrite)}) left out'
                        if self.rewrite else '')
            return (f'{self.path.name}: {verb}: {self.messages} messages in its good chunks '
                    f'indexed{left_out}; the original is kept as '
                    f'{self.path.name}{DAMAGED_SUFFIX}{notes}')
        if self.finalised_before:
            return (f'{self.path.name}: finalised, {self.messages} messages, every chunk '
                    'checks out (left untouched)')
        verb = 'repaired' if self.repaired else 'needs repair'
        damage = (f', {self.damaged_bytes} damaged bytes in the middle left in place'
                  if self.damaged_bytes else '')
        tail = f', {self.tail}' if self.tail else ''
        return (f'{self.path.name}: {verb}: {self.messages} messages in complete chunks kept'
                f'{damage}{tail}{notes}')


def _bag_info(scans: Sequence[McapFile], problems: dict[Path, str]) -> bag_metadata.BagInfo:
    """Describe the files as they will be after repair (topics in channel order).

    problems: {path: text}, to which a file whose `rosbag2` metadata record is damaged is added.
    """
    topics: dict[str, bag_metadata.TopicInfo] = {}
    for scan in scans:
        counts = scan.statistics.channel_message_counts
        for channel_id in sorted(scan.channels):
            channel = scan.channels[channel_id]
            info = topics.get(channel.topic)
            if info is None:
                info = topics[channel.topic] = bag_metadata.TopicInfo(
                    name=channel.topic, type_name=scan.type_of_channel(channel),
                    offered_qos_profiles=channel_qos(channel),
                    type_description_hash=channel.metadata.get('topic_type_hash', ''),
                    serialization_format=channel.message_encoding)
            info.message_count += counts.get(channel_id, 0)
    files = [bag_metadata.file_info(scan.path, scan.statistics) for scan in scans]
    ros_distro = ''
    for scan in scans:
        serialized = scan.metadata.get('rosbag2', {}).get('serialized_metadata')
        if not serialized:
            continue
        try:
            ros_distro = ros_distro or str(
                bag_metadata.load_serialized_metadata(serialized).get('ros_distro') or '')
        except ValueError as error:
            offset = next(m.offset for m in scan.metadata_records if m.name == 'rosbag2')
            problems[scan.path] = (f'the rosbag2 metadata record at byte {offset} is '
                                   f'damaged: {error}')
    return bag_metadata.BagInfo(topics=list(topics.values()), files=files,
                                ros_distro=ros_distro)


def _data_crc(data: rec.ByteData, end: int) -> int:
    crc = 0
    for start in range(0, end, _CRC_BLOCK):
        crc = zlib.crc32(data[start:min(end, start + _CRC_BLOCK)], crc)
    return crc


def _refusal(scan: McapFile, force: bool) -> str:
    """Return why the scanned (unfinalised) file is not repaired ('' if it is)."""
    orphans = sorted(set(scan.statistics.channel_message_counts) - set(scan.channels))
    if orphans:
        # Their channel records were in damaged bytes: no topic to index them under, and
        # readers fail on messages of channels the summary does not list.
        return (f'{scan.problems[0]}; messages on channel ids '
                f'{", ".join(map(str, orphans))} have lost their channel records; left as it is')
    if force:
        return ''
    if scan.damaged:
        return (f'{scan.problems[0]}; {scan.statistics.message_count} messages in '
                f'{len(scan.chunks)} chunks are readable around the damage; left as it is '
                '(use --force to finalise it around the damage, which stays in place)')
    if scan.stop_kind == 'damaged':
        return (f'{scan.problems[-1]}; more data follows the damage, so cutting there would '
                'lose it (use --force to cut anyway)')
    return ''


def _cut_offset(scan: McapFile) -> int:
    """Where repair cuts the scanned file: after its last valid chunk, else after its header."""
    if scan.chunks:
        end: int = scan.chunks[-1].content_end
        return end
    return _end_of_header(scan.data)


def _tail_description(scan: McapFile, cut: int) -> str:
    """Say what becomes of the bytes of the scanned file from cut on ('' if there are none)."""
    data = scan.data
    parts = []
    counts: dict[int | str, int] = {}  # by opcode, and 'rosbag2' for that metadata record
    for opcode, start, end in rec.iter_records(data, cut, scan.end_of_valid_data):
        kind: int | str = opcode
        if opcode == rec.OP_METADATA and rec.parse_metadata(data[start:end])[0] == 'rosbag2':
            kind = 'rosbag2'  # written anew, describing the repaired bag (_closing_records)
        counts[kind] = counts.get(kind, 0) + 1
    indexes = counts.pop(rec.OP_MESSAGE_INDEX, 0)
    if indexes:
        parts.append(f'the {indexes} complete message indexes of the last chunk rebuilt')
    if counts.pop('rosbag2', 0):
        parts.append('its rosbag2 metadata record rewritten')
    data_end = counts.pop(rec.OP_DATA_END, 0)
    if data_end:
        parts.append('its data end record and what followed it (no valid summary) replaced')
    other = sum(counts.values())
    if other:
        parts.append(f'{other} other records after the last chunk dropped')
    rest = len(data) - scan.end_of_valid_data
    if rest and not data_end:
        if scan.stop_kind == 'damaged':
            parts.append(f'{rest} damaged bytes at the end dropped')
        elif not data[scan.end_of_valid_data:].strip(b'\0'):
            parts.append(f'{rest} zero bytes at the end dropped')
        else:
            parts.append(f'{rest} bytes of an incomplete record at the end dropped')
    return ', '.join(parts)


def _closing_records(scan: McapFile, info: bag_metadata.BagInfo, cut: int,
                     statistics: rec.Statistics, chunk_indexes: Sequence[rec.ChunkIndex],
                     metadata_indexes: Sequence[rec.MetadataIndex],
                     rebuild_last: bool = False) -> bytes:
    """Return what is written from cut on: [message indexes], metadata, data end, summary.

    rebuild_last: write new message indexes for the last chunk (those of a killed recorder's
    file may be missing or cut).
    """
    data = scan.data
    tail = bytearray()
    if rebuild_last and chunk_indexes:
        last = chunk_indexes[-1]
        _, records = rec.chunk_records(data[last.chunk_start_offset + rec.RECORD_PREFIX.size:
                                            last.chunk_start_offset + last.chunk_length])
        entries: dict[int, list[tuple[int, int]]] = {}
        for opcode, start, end in rec.iter_records(records):
            if opcode == rec.OP_MESSAGE:
                channel_id, _, log_time, _ = rec.parse_message_header(records, start)
                entries.setdefault(channel_id, []).append(
                    (log_time, start - rec.RECORD_PREFIX.size))
        last.message_index_offsets = {}
        for channel_id in sorted(entries):
            last.message_index_offsets[channel_id] = cut + len(tail)
            tail += rec.message_index_record(channel_id, sorted(entries[channel_id]))
        last.message_index_length = len(tail)
    # Keep the metadata records before the cut, except an old `rosbag2` record: a new one
    # describing the repaired bag is written.
    metadata_indexes = [m for m in metadata_indexes
                        if m.offset + m.length <= cut and m.name != 'rosbag2']
    metadata = rec.metadata_record('rosbag2', {
        'serialized_metadata': bag_metadata.serialized_metadata(info)})
    metadata_indexes.append(rec.MetadataIndex(cut + len(tail), len(metadata), 'rosbag2'))
    tail += metadata
    data_crc = zlib.crc32(tail, _data_crc(data, cut))
    tail += rec.data_end_record(data_crc)
    statistics.metadata_count = len(metadata_indexes)
    tail += rec.summary_and_footer(
        cut + len(tail), [scan.schemas[k] for k in sorted(scan.schemas)],
        [scan.channels[k] for k in sorted(scan.channels)], statistics, chunk_indexes,
        metadata_indexes)
    return bytes(tail)


def _finalise(scan: McapFile, info: bag_metadata.BagInfo) -> None:
    """Cut the scanned (unfinalised) file after its last valid chunk and close it."""
    cut = _cut_offset(scan)
    tail = _closing_records(scan, info, cut, scan.statistics,
                            [chunk.index for chunk in scan.chunks], scan.metadata_records,
                            rebuild_last=True)
    scan.close()
    with open(scan.path, 'r+b') as stream:
        stream.truncate(cut)
        stream.seek(cut)
        stream.write(tail)
        stream.flush()
        os.fsync(stream.fileno())


def _check_finalised(scan: McapFile) -> tuple[list[tuple[ChunkRef, str]], list[str]]:
    """Verify every chunk of a finalised file; return (damaged chunks, index disagreements)."""
    damaged = scan.verify_chunks()
    return damaged, list(scan.problems)


def _plan_rewrite(scan: McapFile, damaged: Sequence[tuple[ChunkRef, str]]) -> None:
    """Make the scan describe the copy of its good chunks (chunks, statistics) in memory."""
    left_out = {id(chunk) for chunk, _ in damaged}
    good = [chunk for chunk in scan.chunks if id(chunk) not in left_out]
    statistics = rec.Statistics(schema_count=len(scan.schemas),
                                channel_count=len(scan.channels))
    counts = statistics.channel_message_counts
    for chunk in good:
        # The chunk's own header says how it is stored: an index that disagrees is not copied.
        header = rec.parse_chunk_header(scan.data[chunk.content_start:chunk.content_end])
        index = chunk.index
        index.compression = header.compression
        index.compressed_size = header.records_size
        index.uncompressed_size = header.uncompressed_size
        if chunk.message_times is not None:
            index.message_start_time, index.message_end_time = chunk.message_times
            chunk.message_start_time, chunk.message_end_time = chunk.message_times
        assert chunk.channel_counts is not None, 'verify_chunks() has read every good chunk'
        for channel_id, count in chunk.channel_counts.items():
            counts[channel_id] = counts.get(channel_id, 0) + count
    timed = [chunk.message_times for chunk in good if chunk.message_times is not None]
    if timed:
        statistics.message_start_time = min(t for t, _ in timed)
        statistics.message_end_time = max(t for _, t in timed)
    statistics.message_count = sum(counts.values())
    statistics.chunk_count = len(good)
    scan.chunks = good
    scan.statistics = statistics


def _data_end_offset(scan: McapFile) -> int:
    """Return where the data end record of a finalised file starts (just before its summary)."""
    if scan.summary_start is None:
        raise RepairError(f'{scan.path.name}: not finalised, so no summary to replace')
    size = rec.RECORD_PREFIX.size + 4
    start: int = scan.summary_start - size
    if start < len(rec.MAGIC) or rec.RECORD_PREFIX.unpack_from(scan.data, start) != (
            rec.OP_DATA_END, 4):
        raise RepairError(f'{scan.path.name}: no data end record before the summary at byte '
                          f'{scan.summary_start}; left as it is')
    return start


def _rewrite(scan: McapFile, info: bag_metadata.BagInfo) -> None:
    """Replace a finalised file by a copy indexing its good chunks; keep the original aside.

    The copy holds the original's data section byte for byte (damaged chunks stay in place,
    not indexed), then a new `rosbag2` metadata record, data end and summary. It is written
    next to the file and renamed over it; the original is kept as <file>.damaged.
    """
    kept = scan.path.with_name(scan.path.name + DAMAGED_SUFFIX)
    cut = _data_end_offset(scan)
    tail = _closing_records(scan, info, cut, scan.statistics,
                            [chunk.index for chunk in scan.chunks], scan.metadata_records)
    partial = scan.path.with_name(scan.path.name + '.repairing')
    try:
        with open(partial, 'xb') as stream:
            for start in range(0, cut, _COPY_BLOCK):
                stream.write(scan.data[start:min(cut, start + _COPY_BLOCK)])
            stream.write(tail)
            stream.flush()
            os.fsync(stream.fileno())
        os.link(scan.path, kept)  # the original, under its new name, before it is replaced
    except OSError:
        _remove(partial)
        raise
    scan.close()
    os.replace(partial, scan.path)


def _remove(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _end_of_header(data: rec.ByteData) -> int:
    for opcode, _, end in rec.iter_records(data, len(rec.MAGIC)):
        if opcode == rec.OP_HEADER:
            return end
        break
    raise RepairError('the file has no complete header record: nothing to keep')


def _review_finalised(scan: McapFile, report: FileReport, force: bool) -> None:
    """Verify a finalised file's chunks; plan its rewrite or say why it is left as it is."""
    damaged, disagreements = _check_finalised(scan)
    if not damaged and not disagreements:
        return
    readable = sum(chunk.message_count for chunk in scan.chunks
                   if chunk.message_count is not None)
    found = '; '.join(
        [f'the chunk at byte {chunk.content_start - rec.RECORD_PREFIX.size} is damaged '
         f'({error})' for chunk, error in damaged] + disagreements)
    kept = scan.path.name + DAMAGED_SUFFIX
    if not force:
        report.problem = (f'{found}; {readable} messages in {len(scan.chunks) - len(damaged)} '
                          f'good chunks are readable; left as it is (use --force to write a '
                          f'readable copy from the good chunks, keeping the original as {kept})')
        return
    if scan.path.with_name(kept).exists():
        report.problem = f'{found}; {kept} exists already: move it away to rewrite the file'
        return
    report.rewrite = tuple(chunk.content_start - rec.RECORD_PREFIX.size for chunk, _ in damaged)
    report.notes = tuple(disagreements)
    _plan_rewrite(scan, damaged)
    report.messages = scan.statistics.message_count


def repair(path: str | os.PathLike[str], check_only: bool = False, force: bool = False
           ) -> tuple[list[FileReport], bool]:
    """Repair a bag directory or .mcap file (see the module docstring).

    Returns ([FileReport] in file order, True if metadata.yaml was (re)written, or with
    check_only: would be).
    """
    path = Path(path)
    if path.is_dir():
        files = bag_files(path)
        if not files:
            raise RepairError(f'{path}: no .mcap files in this directory')
    elif path.exists():
        try:
            check_regular_file(path)
        except ValueError as error:
            raise RepairError(str(error)) from None
        files = [path]
    else:
        raise RepairError(f'{path}: no such bag directory or file')
    scans: list[McapFile] = []
    reports: list[FileReport] = []
    for file_path in files:
        try:
            scans.append(McapFile(file_path))
        except (OSError, ValueError) as error:
            reports.append(FileReport(file_path, False, 0, problem=str(error)))
    scan_reports = []
    for scan in scans:
        report = FileReport(scan.path, scan.finalised, scan.statistics.message_count)
        scan_reports.append(report)
        if scan.finalised:
            _review_finalised(scan, report, force)
    problems: dict[Path, str] = {}
    info = _bag_info(scans, problems)
    for scan, report in zip(scans, scan_reports):
        reports.append(report)
        report.problem = report.problem or problems.get(scan.path, '')
        if report.problem or not report.needs_repair:
            continue
        try:
            if report.rewrite is not None:
                if not check_only:
                    _rewrite(scan, info)
                    report.repaired = True
                continue
            report.damaged_bytes = sum(end - start for start, end in scan.damaged)
            report.problem = _refusal(scan, force)
            if report.problem:
                continue
            report.tail = _tail_description(scan, _cut_offset(scan))
            report.notes = tuple(scan.retimed_chunks)
            if not check_only:
                _finalise(scan, info)
                report.repaired = True
        except (RepairError, rec.McapFormatError, OSError) as error:
            report.problem = str(error)
    for scan in scans:
        scan.close()
    metadata_needed = False
    if path.is_dir() and not any(r.problem for r in reports):
        existing = path / bag_metadata.METADATA_FILE
        metadata_needed = (not existing.is_file() or any(r.needs_repair for r in reports))
        if not metadata_needed:
            try:
                listed = [Path(f.path).name for f in bag_metadata.read_metadata(path).files]
                metadata_needed = listed != [f.name for f in files]
            except ValueError:
                metadata_needed = True
        if not check_only:
            if metadata_needed:
                bag_metadata.write_metadata(path, info)
            try:
                (path / RESERVE_FILE).unlink()  # the killed recorder's closing reserve
            except FileNotFoundError:
                pass
    reports.sort(key=lambda r: files.index(r.path) if r.path in files else len(files))
    return reports, metadata_needed


@entry_point('rotor-impact-bag-repair')
def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (rotor-impact-bag-repair); exit 0 = the bag is (now) finalised."""
    parser = argparse.ArgumentParser(
        prog='rotor-impact-bag-repair',
        description='Finalise the MCAP files and metadata.yaml of a bag whose recorder was '
                    'killed, keeping every complete chunk.')
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--check', action='store_true',
                        help='only report; exit code 1 if the bag needs repair')
    parser.add_argument('--force', action='store_true',
                        help='also finalise a file damaged in the middle (the damage stays in '
                             'place) and cut damaged bytes at the end')
    options = parser.parse_args(argv)
    try:
        reports, metadata_needed = repair(options.bag, check_only=options.check,
                                          force=options.force)
    except RepairError as error:
        print(f'rotor-impact-bag-repair: {error}', file=sys.stderr)
        return 2
    for report in reports:
        print(report.describe())
    if any(r.problem for r in reports):
        return 1
    metadata_path = Path(options.bag) / bag_metadata.METADATA_FILE
    if options.check:
        if metadata_needed:
            print(f'{metadata_path}: needs to be written (missing or out of date)')
        return 1 if metadata_needed or any(r.needs_repair for r in reports) else 0
    if metadata_needed:
        print(f'{metadata_path}: written for {sum(r.messages for r in reports)} messages in '
              f'{len(reports)} files')
    return 0


if __name__ == '__main__':
    sys.exit(main())
