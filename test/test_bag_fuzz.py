"""The bag reader, repair and replay against damaged, truncated and crafted input.

First the cases found by hand (each a defect that was once there), then properties that
Hypothesis checks on randomly damaged bags: no hang, no traceback (only ValueError / OSError
with a message, exit codes 0-2), no allocation above a cap, and repair never leaves fewer
readable messages than the damaged file holds before its first damaged byte.

The example counts are small for the suite; `HYPOTHESIS_PROFILE=fuzz` runs the 'fuzz' profile
of test/conftest.py (20 000 examples per property, or FUZZ_EXAMPLES) by hand, with
`--timeout=0`: 20 000 repairs take longer than the suite's 600 s per test.
"""

import math
import os
import shutil
import struct
import subprocess
import sys
import tracemalloc
import zlib

from fuzz_examples import examples
from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
from rotor_impact_sim.bag import (BagReader, BagWriter, chunk_compression, mcap_records as rec,
                                  QosProfile, read_joint_states)
from rotor_impact_sim.bag.repair import main as repair_main, repair
from rotor_impact_sim.interface.codec import encode_joint_state
from rotor_impact_sim.studies.cli import main as analyze_main
from test_bag_format import write_random_bag
from test_bag_support import node_environment, read_with_mcap, read_with_rosbags
import yaml

MEMORY_CAP = 64 * 2 ** 20  # bytes a reader or repair may allocate for these small bags
SAMPLE_PERIOD = 1_000_000  # ns between the simulator's states in the analysis bag


def chunk_layout(path):
    """[(start, end)] of the chunk records of a finalised .mcap, from its summary."""
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    return sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in chunks)


def unfinalised_bag(directory, chunks=6, compression='zstd'):
    """Write a bag as a killed recorder leaves it: its file cut inside the chunk after `chunks`.

    Returns (path of the .mcap, its bytes, [(start, end)] of its complete chunks, messages per
    chunk).
    """
    write_random_bag(directory, count=900, flush_every=100, compression=compression)
    path = directory / f'{directory.name}_0.mcap'
    layout = chunk_layout(path)
    data = path.read_bytes()[:layout[chunks][0] + 40]
    path.write_bytes(data)
    (directory / 'metadata.yaml').unlink()
    return path, data, layout[:chunks], 100


def messages_readable(path):
    """Messages rotor_impact_sim's reader gets out of a bag (0 if it refuses it)."""
    try:
        with BagReader(path) as bag:
            return sum(1 for _ in bag.messages())
    except ValueError:
        return 0


def peak_allocation(function):
    """Run function(); return the peak of what it allocated (bytes) as tracemalloc sees it."""
    tracemalloc.start()
    try:
        function()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


# --- repair keeps what a reader can read ----------------------------------------------------
def test_a_damaged_record_length_is_read_past_and_repair_keeps_the_file(tmp_path, capsys):
    path, data, complete, per_chunk = unfinalised_bag(tmp_path / 'bag')
    damaged = bytearray(data)
    damaged[complete[0][0] + 1:complete[0][0] + 9] = struct.pack('<Q', 2 ** 63)
    path.write_bytes(bytes(damaged))
    with BagReader(tmp_path / 'bag') as bag:
        assert sum(1 for _ in bag.messages()) == len(complete) * per_chunk
        assert any(f'chunk record at byte {complete[0][0]} is damaged' in problem
                   for problem in bag.problems)
    # Not sure what else is wrong: the file is left byte for byte, and the reason is given.
    assert repair_main([str(tmp_path / 'bag')]) == 1
    output = capsys.readouterr().out
    assert 'NOT repaired' in output and '--force' in output
    assert path.read_bytes() == bytes(damaged)
    assert not (tmp_path / 'bag' / 'metadata.yaml').exists()
    assert repair_main(['--force', str(tmp_path / 'bag')]) == 0
    kept = len(complete) * per_chunk
    assert sum(len(v) for v in read_with_mcap(tmp_path / 'bag', decode=False).values()) == kept
    assert sum(len(v) for v in read_with_rosbags(tmp_path / 'bag', decode=False).values()) == kept
    assert path.read_bytes()[:complete[-1][1]] == bytes(damaged[:complete[-1][1]])


def test_an_lz4_chunk_without_its_frame_end_is_damaged_though_all_its_bytes_decompress():
    """The mcap and rosbags readers refuse such a chunk; ours must not keep it as complete."""
    lz4_frame = pytest.importorskip('lz4.frame')
    payload = bytes(range(256)) * 40
    frame = lz4_frame.compress(payload)
    assert chunk_compression.decompress('lz4', frame, len(payload)) == payload
    for damaged in (frame[:-4], frame[:-4] + bytes([0x80, 0, 0, 0]), frame[:-1]):
        with pytest.raises(chunk_compression.ChunkCompressionError, match='lz4 chunk'):
            chunk_compression.decompress('lz4', damaged, len(payload))


def test_a_zstd_chunk_cut_before_its_checksum_is_damaged_though_all_its_bytes_decompress():
    zstandard = pytest.importorskip('zstandard')
    payload = bytes(range(256)) * 40
    frame = zstandard.ZstdCompressor(write_checksum=True).compress(payload)
    assert chunk_compression.decompress('zstd', frame, len(payload)) == payload
    for damaged in (frame[:-1], frame[:-4], frame[:-1] + bytes([frame[-1] ^ 0x80])):
        with pytest.raises(chunk_compression.ChunkCompressionError, match='zstd chunk'):
            chunk_compression.decompress('zstd', damaged, len(payload))


def test_a_destroyed_chunk_is_skipped_to_the_next_valid_one(tmp_path):
    path, data, complete, per_chunk = unfinalised_bag(tmp_path / 'bag', compression='lz4')
    damaged = bytearray(data)
    start, end = complete[2]
    damaged[start:end] = bytes(end - start)  # zeros over the whole third chunk
    path.write_bytes(bytes(damaged))
    with BagReader(path) as bag:
        assert sum(1 for _ in bag.messages()) == (len(complete) - 1) * per_chunk
        # The damaged chunk's message indexes are read past with it.
        assert f'bytes {start} to {complete[3][0]} are damaged' in ' '.join(bag.problems)
    reports, _ = repair(tmp_path / 'bag', force=True)
    assert reports[0].repaired and reports[0].damaged_bytes == complete[3][0] - start
    with BagReader(tmp_path / 'bag') as bag:
        assert bag.finalised and sum(1 for _ in bag.messages()) == (len(complete) - 1) * per_chunk


# --- chunk times outside the CRC -------------------------------------------------------------
BIT_60 = 1 << 60  # a flip there moves a time of 2023 by 36.5 years


def flip_start_time(data, chunk_start):
    """Flip bit 60 of the message_start_time in the chunk record at chunk_start."""
    damaged = bytearray(data)
    field = chunk_start + rec.RECORD_PREFIX.size
    value = struct.unpack_from('<Q', damaged, field)[0]
    struct.pack_into('<Q', damaged, field, value ^ BIT_60)
    return bytes(damaged)


def test_a_flipped_chunk_start_time_is_replaced_by_its_messages_times(tmp_path, capsys):
    path, data, complete, per_chunk = unfinalised_bag(tmp_path / 'bag')
    with BagReader(path) as bag:
        true_start, true_end = bag.start_time, bag.end_time
    path.write_bytes(flip_start_time(data, complete[2][0]))
    with BagReader(tmp_path / 'bag') as bag:
        assert (bag.start_time, bag.end_time) == (true_start, true_end)
        times = [m.log_time for m in bag.messages()]
        assert len(times) == len(complete) * per_chunk and times == sorted(times)
        flipped = struct.unpack_from('<Q', data, complete[2][0] + rec.RECORD_PREFIX.size)[0]
        said = (f'the chunk at byte {complete[2][0]}: its header says its messages span '
                f'{flipped ^ BIT_60} to')
        assert any(said in problem and "indexed by its messages' times" in problem
                   for problem in bag.problems), bag.problems
    # The repair indexes the chunk by its messages' times, and says why.
    assert repair_main([str(tmp_path / 'bag')]) == 0
    output = capsys.readouterr().out
    assert said in output, output
    with BagReader(tmp_path / 'bag') as bag:
        assert bag.finalised and not bag.problems
        assert (bag.start_time, bag.end_time) == (true_start, true_end)
    metadata = (tmp_path / 'bag' / 'metadata.yaml').read_text()
    assert f'nanoseconds: {true_end - true_start}' in metadata, metadata
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_start_time == true_start
    assert min(c.message_start_time for c in summary.chunk_indexes) == true_start


def test_replay_plays_a_bag_with_a_flipped_chunk_start_time_at_once(tmp_path):
    path, data, complete, _ = unfinalised_bag(tmp_path / 'bag')
    path.write_bytes(flip_start_time(data, complete[0][0]))
    replay = subprocess.run(
        [sys.executable, '-m', 'rotor_impact_sim.nodes.replay', str(tmp_path / 'bag'),
         '--rate', '10'], capture_output=True, text=True, timeout=120, env=node_environment())
    assert replay.returncode == 0, replay.stderr
    assert f'chunk at byte {complete[0][0]}: its header says' in replay.stderr, replay.stderr
    assert f'replayed {len(complete) * 100} messages' in replay.stderr, replay.stderr


# --- finalised files: every chunk is checked ---------------------------------------------------
def rewrite_summary(data, change):
    """Apply change(bytearray, start, end) to each chunk index record; fix the footer CRC."""
    data = bytearray(data)
    footer_start = len(data) - rec.FOOTER_LENGTH
    summary_start = rec.parse_footer(bytes(data[footer_start:]))[0]
    for opcode, start, end in rec.iter_records(bytes(data), summary_start, footer_start):
        if opcode == rec.OP_CHUNK_INDEX:
            change(data, start, end)
    crc_end = footer_start + rec.RECORD_PREFIX.size + 16
    struct.pack_into('<I', data, crc_end, zlib.crc32(data[summary_start:crc_end]))
    return bytes(data)


def test_check_and_force_on_a_finalised_file_with_a_damaged_chunk(tmp_path, capsys):
    write_random_bag(tmp_path / 'bag', count=900, flush_every=100, compression='none')
    path = tmp_path / 'bag' / 'bag_0.mcap'
    layout = chunk_layout(path)
    data = bytearray(path.read_bytes())
    data[layout[4][0] + 80] ^= 0xFF  # inside the records: the chunk's CRC no longer matches
    damaged = bytes(data)
    path.write_bytes(damaged)
    for arguments in (['--check'], []):
        assert repair_main(arguments + [str(tmp_path / 'bag')]) == 1, arguments
        output = capsys.readouterr().out
        assert (f'NOT repaired: the chunk at byte {layout[4][0]} is damaged (chunk CRC '
                'mismatch); 800 messages in 8 good chunks are readable') in output, output
        assert path.read_bytes() == damaged
    assert repair_main(['--check', '--force', str(tmp_path / 'bag')]) == 1
    output = capsys.readouterr().out
    assert f'needs a rewrite: 800 messages in its good chunks indexed, 1 damaged chunk (at ' \
           f'byte {layout[4][0]}) left out' in output, output
    assert path.read_bytes() == damaged
    assert repair_main(['--force', str(tmp_path / 'bag')]) == 0
    output = capsys.readouterr().out
    assert 'rewritten: 800 messages' in output and 'bag_0.mcap.damaged' in output, output
    assert (tmp_path / 'bag' / 'bag_0.mcap.damaged').read_bytes() == damaged
    assert sum(len(v) for v in read_with_mcap(tmp_path / 'bag', decode=False).values()) == 800
    assert sum(len(v) for v in read_with_rosbags(tmp_path / 'bag', decode=False).values()) == 800
    with BagReader(tmp_path / 'bag') as bag:
        assert sum(1 for _ in bag.messages()) == 800 and bag.message_count == 800
        bag.check_complete()
    metadata = (tmp_path / 'bag' / 'metadata.yaml').read_text()
    assert 'message_count: 800' in metadata
    assert repair_main(['--check', str(tmp_path / 'bag')]) == 0
    assert 'every chunk checks out' in capsys.readouterr().out


def test_a_finalised_index_whose_times_disagree_with_its_chunk_is_said_and_rewritten(
        tmp_path, capsys):
    write_random_bag(tmp_path / 'bag', count=900, flush_every=100, compression='lz4')
    path = tmp_path / 'bag' / 'bag_0.mcap'
    layout = chunk_layout(path)
    with BagReader(path) as bag:
        true_start = bag.start_time
    chunk = [0]

    def flip_third(data, start, end):
        chunk[0] += 1
        if chunk[0] == 3:
            struct.pack_into('<Q', data, start, struct.unpack_from('<Q', data, start)[0] ^ BIT_60)
    path.write_bytes(rewrite_summary(path.read_bytes(), flip_third))
    said = f'the chunk at byte {layout[2][0]}: its index says its messages span'
    with BagReader(tmp_path / 'bag') as bag:
        assert bag.finalised and sum(1 for _ in bag.messages()) == 900
        assert any(said in problem for problem in bag.problems), bag.problems
        with pytest.raises(ValueError, match='its index says'):
            bag.check_complete()
    assert repair_main(['--check', str(tmp_path / 'bag')]) == 1
    assert said in capsys.readouterr().out
    assert repair_main(['--force', str(tmp_path / 'bag')]) == 0
    assert said in capsys.readouterr().out
    with BagReader(tmp_path / 'bag') as bag:
        assert sum(1 for _ in bag.messages()) == 900 and not bag.problems
        assert bag.start_time == true_start
    assert repair_main(['--check', str(tmp_path / 'bag')]) == 0


def test_repair_says_it_rebuilds_complete_message_indexes(tmp_path, capsys):
    write_random_bag(tmp_path / 'bag', count=900, flush_every=100, compression='zstd')
    path = tmp_path / 'bag' / 'bag_0.mcap'
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        last = max(make_reader(stream).get_summary().chunk_indexes,
                   key=lambda c: c.chunk_start_offset)
    # Killed after the last chunk and its message indexes were written, whole.
    indexes_end = last.chunk_start_offset + last.chunk_length + last.message_index_length
    path.write_bytes(path.read_bytes()[:indexes_end])
    assert repair_main([str(tmp_path / 'bag')]) == 0
    output = capsys.readouterr().out
    assert 'the 3 complete message indexes of the last chunk rebuilt' in output, output
    assert 'incomplete' not in output and 'dropped' not in output, output
    # Cut inside a message index: that one is incomplete, and said so.
    shutil.rmtree(tmp_path / 'bag')
    write_random_bag(tmp_path / 'bag', count=900, flush_every=100, compression='zstd')
    path.write_bytes(path.read_bytes()[:indexes_end - 5])
    assert repair_main([str(tmp_path / 'bag')]) == 0
    output = capsys.readouterr().out
    assert 'the 2 complete message indexes of the last chunk rebuilt' in output, output
    assert 'bytes of an incomplete record at the end dropped' in output, output


# --- crafted bags ---------------------------------------------------------------------------
def crafted_chunk_file(path, claimed_size, records=None, finalised=False):
    """Write a file with one zstd chunk (a frame with no content size) claiming claimed_size.

    The records are a real schema, channel and message, so the chunk is what a writer would
    make but for the size it claims.
    """
    import zstandard
    if records is None:
        records = (rec.schema_record(rec.Schema(1, 'std_msgs/msg/String', 'ros2msg', b'string'))
                   + rec.channel_record(rec.Channel(1, 1, '/t', 'cdr', {}))
                   + rec.record(rec.OP_MESSAGE, struct.pack('<HIQQ', 1, 1, 5, 5) + b'\0' * 8))
    compressed = zstandard.ZstdCompressor(write_content_size=False).compress(records)
    chunk = rec.chunk_record(5, 5, claimed_size, zlib.crc32(records), 'zstd', compressed)
    data = rec.MAGIC + rec.header_record('ros2', 'test') + chunk
    if finalised:
        index = rec.ChunkIndex(5, 5, len(data) - len(chunk), len(chunk), {}, 0, 'zstd',
                               len(compressed), claimed_size)
        data += rec.data_end_record(0)
        data += rec.summary_and_footer(
            len(data), [rec.Schema(1, 'std_msgs/msg/String', 'ros2msg', b'string')],
            [rec.Channel(1, 1, '/t', 'cdr', {})],
            rec.Statistics(1, 1, 1, 0, 0, 1, 5, 5, {1: 1}), [index], [])
    path.write_bytes(data)
    return path


@pytest.mark.parametrize('finalised', [False, True])
@pytest.mark.parametrize('claimed_size', [2 ** 40, 2 ** 29])
def test_a_chunk_claiming_a_huge_size_allocates_nothing_like_it(tmp_path, capsys, finalised,
                                                                claimed_size):
    path = crafted_chunk_file(tmp_path / 'crafted.mcap', claimed_size, finalised=finalised)

    def read():
        with BagReader(path) as bag:
            assert list(bag.messages()) == []
            assert bag.problems
    assert peak_allocation(read) < MEMORY_CAP
    assert peak_allocation(lambda: repair_main([str(path)])) < MEMORY_CAP
    assert 'Traceback' not in capsys.readouterr().err
    with pytest.raises(chunk_compression.ChunkCompressionError,
                       match='claims 1099511627776 uncompressed bytes'):
        chunk_compression.decompress('zstd', b'', 2 ** 40)


def test_a_corrupted_rosbag2_metadata_record_is_a_clear_error(tmp_path, capsys):
    write_random_bag(tmp_path / 'bag', count=300)
    path = tmp_path / 'bag' / 'bag_0.mcap'
    data = path.read_bytes()
    # The record is in the data section (no CRC the reader checks): the file stays finalised.
    assert data.count(b'storage_identifier: mcap') == 1
    path.write_bytes(data.replace(b'storage_identifier: mcap', b'storage_identifier: `cap'))
    for arguments in (['--check'], []):
        assert repair_main(arguments + [str(tmp_path / 'bag')]) == 1
        output = capsys.readouterr()
        assert 'rosbag2 metadata record at byte' in output.out
        assert 'not valid YAML' in output.out and 'Traceback' not in output.err


def test_check_wants_the_missing_metadata_yaml_that_a_repair_writes(tmp_path, capsys):
    write_random_bag(tmp_path / 'bag', count=300)
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    assert repair_main(['--check', str(tmp_path / 'bag')]) == 1
    assert 'metadata.yaml: needs to be written' in capsys.readouterr().out
    assert not (tmp_path / 'bag' / 'metadata.yaml').exists()
    assert repair_main([str(tmp_path / 'bag')]) == 0
    assert repair_main(['--check', str(tmp_path / 'bag')]) == 0


# --- analyze bag: what the reader could not read is said -------------------------------------
def write_simulator_bag(directory, seconds=3.0):
    """Write a bag of the simulator's three JointState topics at 1 kHz, a 100 rad/s motion."""
    bag = BagWriter(directory, compression='zstd', chunk_size=64 * 1024)
    qos = [QosProfile()]
    topics = {name: bag.add_topic(f'/{name}/state', 'sensor_msgs/msg/JointState', qos)
              for name in ('casing', 'impact_body', 'baseplate')}
    t0 = 1_700_000_000_000_000_000
    for k in range(int(seconds * 1e9 / SAMPLE_PERIOD)):
        stamp = k * SAMPLE_PERIOD
        phase = 100.0 * stamp * 1e-9
        for name, topic in topics.items():
            amplitude = {'casing': 1e-3, 'impact_body': 2e-3, 'baseplate': 5e-4}[name]
            bag.write(topic, t0 + stamp, t0 + stamp, encode_joint_state(
                stamp, [name], [amplitude * math.sin(phase)],
                [100.0 * amplitude * math.cos(phase)], [0.0]))
    bag.close()
    return directory


def test_analyze_bag_says_a_bag_is_truncated_or_damaged(tmp_path, capsys):
    source = write_simulator_bag(tmp_path / 'run')
    path = source / 'run_0.mcap'
    assert analyze_main(['bag', str(source), '--out', str(tmp_path / 'whole'),
                         '--no-progress']) == 0
    layout = chunk_layout(path)
    truncated = tmp_path / 'truncated'
    shutil.copytree(source, truncated)
    (truncated / 'metadata.yaml').unlink()
    (truncated / 'run_0.mcap').write_bytes(path.read_bytes()[:layout[len(layout) // 2][0] + 99])
    assert analyze_main(['bag', str(truncated), '--out', str(tmp_path / 'a'),
                         '--no-progress']) == 2
    error = capsys.readouterr().err
    assert 'incomplete' in error and 'rotor-impact-bag-repair' in error
    flipped = tmp_path / 'flipped'
    shutil.copytree(source, flipped)
    data = bytearray(path.read_bytes())
    for start, end in layout[1:]:
        data[(start + end) // 2] ^= 0x40
    (flipped / 'run_0.mcap').write_bytes(bytes(data))
    assert analyze_main(['bag', str(flipped), '--out', str(tmp_path / 'b'),
                         '--no-progress']) == 2
    error = capsys.readouterr().err
    assert 'damaged' in error and 'skipped' in error and 'zero-size' not in error
    # In Python, what is readable can still be had.
    states = read_joint_states(flipped, allow_incomplete=True)
    assert 0 < states['/casing/state'].t.size < 3000


# --- non-regular files ----------------------------------------------------------------------
def test_a_fifo_is_refused_not_waited_on(tmp_path, capsys):
    fifo = tmp_path / 'bag.mcap'
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match='a FIFO, not a regular file'):
        BagReader(fifo)
    directory = tmp_path / 'bag'
    directory.mkdir()
    os.mkfifo(directory / 'metadata.yaml')
    with pytest.raises(ValueError, match='a FIFO, not a regular file'):
        BagReader(directory)
    assert repair_main([str(fifo)]) == 2
    assert 'a FIFO, not a regular file' in capsys.readouterr().err
    assert analyze_main(['bag', str(fifo), '--out', str(tmp_path / 'a'), '--no-progress']) == 2
    assert 'a FIFO, not a regular file' in capsys.readouterr().err
    replay = subprocess.run([sys.executable, '-m', 'rotor_impact_sim.nodes.replay', str(fifo)],
                            capture_output=True, text=True, timeout=30, env=node_environment())
    assert replay.returncode == 2 and 'a FIFO, not a regular file' in replay.stderr


# --- properties -----------------------------------------------------------------------------
class SampleBags(dict):
    """{compression: (finalised bytes, unfinalised bytes, [(start, end)] of the chunks)}."""

    def __repr__(self):  # Hypothesis prints it with a failing example
        return f'SampleBags({", ".join(self)})'


@pytest.fixture(scope='module')
def sample_bags(tmp_path_factory):
    """Bags of 6 chunks of 40 messages, each compression; see SampleBags."""
    bags = SampleBags()
    for compression in ('none', 'zstd', 'lz4'):
        directory = tmp_path_factory.mktemp('sample') / compression
        write_random_bag(directory, count=240, flush_every=40, compression=compression)
        path = directory / f'{compression}_0.mcap'
        layout = chunk_layout(path)
        finalised = path.read_bytes()
        bags[compression] = (finalised, finalised[:layout[-1][1]], layout)
    return bags


def damage(data, draw, layout):
    """Return (damaged bytes, offset of the first changed byte) drawn by Hypothesis."""
    data = bytearray(data)
    kind = draw(st.sampled_from(['truncate', 'flip', 'length', 'chunk_size', 'frame']))
    if kind == 'truncate':
        cut = draw(st.integers(0, len(data) - 1))
        return bytes(data[:cut]), cut
    if kind == 'flip':
        positions = sorted(draw(st.lists(st.integers(0, len(data) - 1), min_size=1,
                                         max_size=4)))
        for position in positions:
            data[position] ^= draw(st.integers(1, 255))
        return bytes(data), positions[0]
    start, end = layout[draw(st.integers(0, len(layout) - 1))]
    value = draw(st.sampled_from([0, 1, 2 ** 31, 2 ** 40, 2 ** 63, 2 ** 64 - 1])
                 | st.integers(0, 2 ** 64 - 1))
    if kind == 'length':  # the record's own length
        field = start + 1
    elif kind == 'chunk_size':  # the chunk's uncompressed size
        field = start + rec.RECORD_PREFIX.size + 16
    else:  # the compressed frame: a byte inside it, or its records length field
        name_length = struct.unpack_from('<I', data, start + 9 + rec.CHUNK_FIXED.size)[0]
        field = start + 9 + rec.CHUNK_FIXED.size + 4 + name_length
        if draw(st.booleans()):
            position = draw(st.integers(field + 8, end - 1))
            data[position] ^= draw(st.integers(1, 255))
            return bytes(data), position
    data[field:field + 8] = struct.pack('<Q', value)
    return bytes(data), field


def messages_before(layout, first_damage, per_chunk=40):
    """Messages in the chunks (and their indexes) wholly before the first damaged byte."""
    return per_chunk * sum(1 for _, end in layout if end <= first_damage)


FUZZ_SETTINGS = settings(max_examples=examples(150), deadline=None,
                         suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                HealthCheck.too_slow])


@FUZZ_SETTINGS
@given(st.data(), st.sampled_from(['none', 'zstd', 'lz4']), st.booleans())
def test_reader_on_damaged_bags_never_crashes_or_overallocates(sample_bags, tmp_path, data,
                                                               compression, finalised):
    whole, unfinalised, layout = sample_bags[compression]
    damaged, first_damage = damage(whole if finalised else unfinalised, data.draw, layout)
    path = tmp_path / f'{compression}_{finalised}.mcap'
    path.write_bytes(damaged)
    count = []

    def read():
        count.append(messages_readable(path))
    assert peak_allocation(read) < MEMORY_CAP + len(damaged)
    assert count[0] >= messages_before(layout, first_damage)


@FUZZ_SETTINGS
@given(st.data(), st.sampled_from(['none', 'zstd', 'lz4']), st.booleans(), st.booleans())
def test_repair_never_leaves_fewer_readable_messages(sample_bags, tmp_path, data, compression,
                                                     finalised, force):
    whole, unfinalised, layout = sample_bags[compression]
    damaged, first_damage = damage(whole if finalised else unfinalised, data.draw, layout)
    case = tmp_path / f'case_{compression}_{finalised}_{force}'
    shutil.rmtree(case, ignore_errors=True)
    case.mkdir()
    path = case / 'case_0.mcap'
    path.write_bytes(damaged)
    before = max(messages_readable(path), messages_before(layout, first_damage))
    codes = []
    peak = peak_allocation(lambda: codes.append(repair_main(
        (['--force'] if force else []) + [str(case)])))
    assert codes[0] in (0, 1, 2) and peak < MEMORY_CAP + len(damaged)
    assert messages_readable(case) >= before
    if codes[0] != 0:
        assert path.read_bytes() == damaged  # not repaired: left untouched
    elif path.read_bytes() != damaged:  # repaired: independent readers read as much as ours
        assert sum(len(v) for v in read_with_mcap(case, decode=False).values()) >= before


# --- chunk headers whose fields disagree with their messages ---------------------------------
CHUNK_FIELDS = ('message_start_time', 'message_end_time', 'uncompressed_size', 'crc',
                'compression')


def disagreeing_chunk(data, draw, layout):
    """Return (bytes, chunk start, field) with one header field of one chunk changed."""
    start, end = layout[draw(st.integers(0, len(layout) - 1))]
    field = draw(st.sampled_from(CHUNK_FIELDS))
    content = start + rec.RECORD_PREFIX.size
    data = bytearray(data)
    if field == 'compression':
        name_length = struct.unpack_from('<I', data, content + rec.CHUNK_FIXED.size)[0]
        name_end = content + rec.CHUNK_FIXED.size + 4 + name_length
        old = bytes(data[name_end - name_length:name_end]).decode()
        new = draw(st.sampled_from([c for c in rec.COMPRESSIONS if c != old]))
        chunk = (bytes(data[content:content + rec.CHUNK_FIXED.size]) + rec.pack_string(new)
                 + bytes(data[name_end:end]))
        return bytes(data[:start]) + rec.record(rec.OP_CHUNK, chunk) + bytes(data[end:]), \
            start, field
    offset, size = {'message_start_time': (0, 8), 'message_end_time': (8, 8),
                    'uncompressed_size': (16, 8), 'crc': (24, 4)}[field]
    old = int.from_bytes(data[content + offset:content + offset + size], 'little')
    new = draw(st.integers(0, 2 ** (8 * size) - 1).filter(lambda value: value != old)
               | st.sampled_from([0, (old ^ BIT_60) % 2 ** (8 * size), 2 ** (8 * size) - 1])
               .filter(lambda value: value != old))
    data[content + offset:content + offset + size] = new.to_bytes(size, 'little')
    return bytes(data), start, field


def read_all(path):
    """Return (messages, start time, end time, problems) as our reader gives them."""
    with BagReader(path) as bag:
        messages = list(bag.messages())
        return messages, bag.start_time, bag.end_time, bag.problems


@FUZZ_SETTINGS
@given(st.data(), st.sampled_from(['none', 'zstd', 'lz4']), st.booleans())
def test_reader_takes_a_chunks_times_from_its_messages_and_loses_nothing_silently(
        sample_bags, tmp_path, data, compression, finalised):
    whole, unfinalised, layout = sample_bags[compression]
    original = whole if finalised else unfinalised
    path = tmp_path / f'{compression}_{finalised}.mcap'
    path.write_bytes(original)
    truth, true_start, true_end, _ = read_all(path)
    changed, _, field = disagreeing_chunk(original, data.draw, layout)
    path.write_bytes(changed)
    try:
        messages, start, end, problems = read_all(path)
    except ValueError:
        return  # refused with a message: nothing read, nothing wrong said
    times = [m.log_time for m in messages]
    assert times == sorted(times)
    assert {(m.topic, m.log_time, m.data) for m in messages} <= {
        (m.topic, m.log_time, m.data) for m in truth}
    if messages:  # the bag's times are its messages' times, whatever a header says
        assert true_start <= start <= times[0] and times[-1] <= end <= true_end, field
    assert len(messages) == len(truth) or problems, field


@FUZZ_SETTINGS
@given(st.data(), st.sampled_from(['none', 'zstd', 'lz4']), st.booleans(), st.booleans())
def test_repair_writes_no_time_a_chunk_header_made_up(sample_bags, tmp_path, data,
                                                      compression, finalised, force):
    whole, unfinalised, layout = sample_bags[compression]
    original = whole if finalised else unfinalised
    case = tmp_path / f'case_{compression}_{finalised}_{force}'
    shutil.rmtree(case, ignore_errors=True)
    case.mkdir()
    path = case / 'case_0.mcap'
    path.write_bytes(original)
    truth, true_start, true_end, _ = read_all(path)
    changed, _, field = disagreeing_chunk(original, data.draw, layout)
    path.write_bytes(changed)
    before = messages_readable(path)
    code = repair_main((['--force'] if force else []) + [str(case)])
    assert code in (0, 1), field
    if code == 1:
        assert path.read_bytes() == changed  # not repaired: left untouched
        return
    messages, start, end, problems = read_all(case)
    assert not problems and len(messages) >= before, (field, problems)
    if messages:
        assert (start, end) == (messages[0].log_time, max(m.log_time for m in messages))
        assert true_start <= start and end <= true_end
    metadata = yaml.safe_load((case / 'metadata.yaml').read_text())
    information = metadata['rosbag2_bagfile_information']
    assert information['message_count'] == len(messages)
    assert information['duration']['nanoseconds'] <= true_end - true_start
    if path.read_bytes() != changed:  # rewritten: an independent reader agrees
        assert sum(len(v) for v in read_with_mcap(case, decode=False).values()) == len(messages)
