"""Helpers shared by the bag, recorder and replay tests (no tests here).

Two bag readers independent of rotor_impact_sim: the `mcap` library with its ROS 2 decoder
(mcap-ros2-support), and `rosbags` with types built from the bag's own schemas. Plus process
helpers for the tests that run nodes as separate processes with real DDS (conftest.py gives the
session its own ROS domain).
"""

import array
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

REPOSITORY = Path(__file__).resolve().parent.parent


# --- independent readers ----------------------------------------------------------------
def mcap_files(path):
    """List the .mcap files of a bag directory (metadata.yaml order if it has one) or [file]."""
    path = Path(path)
    if path.is_file():
        return [path]
    metadata = path / 'metadata.yaml'
    if metadata.is_file():
        import yaml
        info = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
        return [path / p for p in info['relative_file_paths']]

    def number(file_path):
        return int(re.search(r'_(\d+)\.mcap$', file_path.name).group(1))
    return sorted(path.glob('*.mcap'), key=number)


def read_with_mcap(path, decode=True):
    """{topic: [(log_time, publish_time, sequence, data, decoded or None)]} via `mcap`.

    Reads every file through its summary with CRC validation, in log-time order.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    messages = {}
    for file_path in mcap_files(path):
        with open(file_path, 'rb') as stream:
            reader = make_reader(stream, validate_crcs=True,
                                 decoder_factories=[DecoderFactory()] if decode else [])
            if decode:
                items = ((channel, message, decoded)
                         for _, channel, message, decoded in reader.iter_decoded_messages())
            else:
                items = ((channel, message, None)
                         for _, channel, message in reader.iter_messages())
            for channel, message, decoded in items:
                messages.setdefault(channel.topic, []).append(
                    (message.log_time, message.publish_time, message.sequence,
                     bytes(message.data), decoded))
    return messages


def read_with_rosbags(path, decode=True):
    """{topic: [(timestamp, data, decoded or None)]} via `rosbags` (types from the bag)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores
    typestore = get_typestore(Stores.EMPTY)
    messages = {}
    with Reader(path) as reader:
        if decode:
            for connection in reader.connections:
                typestore.register(get_types_from_msg(connection.msgdef.data,
                                                      connection.msgtype))
        for connection, timestamp, data in reader.messages():
            decoded = (typestore.deserialize_cdr(data, connection.msgtype) if decode
                       else None)
            messages.setdefault(connection.topic, []).append((timestamp, bytes(data),
                                                              decoded))
    return messages


def plain(value, reference):
    """Convert a decoded value (any decoder) to plain Python along an rclpy message."""
    if hasattr(reference, 'get_fields_and_field_types'):
        return {name: plain(getattr(value, name), getattr(reference, name))
                for name in reference.get_fields_and_field_types()}
    if isinstance(reference, (list, tuple, array.array)) or hasattr(reference, 'dtype'):
        items = list(value)
        references = list(reference)
        if len(items) != len(references):
            return ('length', len(items))
        return [plain(v, r) for v, r in zip(items, references)]
    if isinstance(reference, float):
        return float(value)
    if isinstance(reference, int):
        return int(value)
    return value


def expected_plain(message):
    """Convert an rclpy message to plain Python (the reference for plain())."""
    return plain(message, message)


# --- processes ------------------------------------------------------------------------
def node_environment():
    """Our environment (the session's ROS domain) with the source tree importable."""
    environment = dict(os.environ)
    paths = [str(REPOSITORY)] + [p for p in environment.get('PYTHONPATH', '').split(os.pathsep)
                                 if p]
    environment['PYTHONPATH'] = os.pathsep.join(paths)
    environment.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    environment['PYTHONUNBUFFERED'] = '1'
    return environment


def start(module, arguments, log_path, preexec_fn=None):
    """Start `python -m module arguments...` with stdout and stderr to log_path."""
    with open(log_path, 'w') as log:
        return subprocess.Popen([sys.executable, '-m', module] + list(arguments), stdout=log,
                                stderr=subprocess.STDOUT, env=node_environment(),
                                preexec_fn=preexec_fn)


def run(module, arguments, timeout=60.0):
    """Run `python -m module arguments...` to completion; returns the CompletedProcess."""
    return subprocess.run([sys.executable, '-m', module] + list(arguments),
                          capture_output=True, text=True, env=node_environment(),
                          timeout=timeout)


def stop(process, signum=signal.SIGINT, timeout=20.0):
    """Signal a process and wait for it (killing it after timeout); returns its exit code."""
    from rotor_impact_sim.core.processes import stop_node
    return stop_node(process, signum, timeout)


def wait_for(predicate, timeout, interval=0.02):
    """Poll predicate until it is true or timeout [s] passes; returns its last value."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(interval)


def wait_for_log(log_path, pattern, timeout):
    """Wait until log_path contains the regular expression; returns the match or None."""
    return wait_for(lambda: re.search(pattern, Path(log_path).read_text(errors='replace')),
                    timeout)


SMALL_DISK_SCRIPT = """
mount -t tmpfs -o "size=$1" tmpfs "$2" || exit 97
disk="$2"; out="$3"; shift 3
"$@"; status=$?
cp -a "$disk"/. "$out"/
exit $status
"""
NO_SMALL_DISK = 97


def run_on_small_disk(size, disk, out, argv, timeout=120.0, **popen):
    """Run argv with a small file system mounted at disk, then copy its contents to out.

    The tmpfs (size e.g. '2m') lives in a mount namespace of its own (unshare), so nothing
    outside sees it or has to clean it up. Returns the CompletedProcess, or None where this
    machine cannot do that (no unshare, or mounting not allowed).
    """
    Path(disk).mkdir(parents=True, exist_ok=True)
    Path(out).mkdir(parents=True, exist_ok=True)
    command = ['unshare', '--mount', '--map-root-user', 'sh', '-c', SMALL_DISK_SCRIPT, 'sh',
               size, str(disk), str(out)] + list(argv)
    try:
        result = subprocess.run(command, capture_output=True, text=True, env=node_environment(),
                                timeout=timeout, **popen)
    except FileNotFoundError:
        return None
    if result.returncode == NO_SMALL_DISK or 'unshare:' in result.stderr:
        return None
    return result


def recorder_arguments(output, **parameters):
    """--ros-args for the recorder: output and further parameters (lists as YAML)."""
    arguments = ['--ros-args', '-p', f'output:={output}']
    for name, value in parameters.items():
        if isinstance(value, (list, tuple)):
            value = '[' + ', '.join(f"'{v}'" for v in value) + ']'
        elif isinstance(value, bool):
            value = 'true' if value else 'false'
        arguments += ['-p', f'{name}:={value}']
    return arguments
