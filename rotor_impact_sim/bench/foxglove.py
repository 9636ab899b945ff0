"""What the Foxglove relay costs: idle, and with one client subscribed to the 1-kHz states.

    rotor-impact-bench foxglove --duration 10

The simulator (1 kHz, real time) and the relay run as processes; each one's CPU time is read
from /proc/<pid>/stat over `duration` seconds of wall clock and given in % of one core, first
with no client connected, then with one WebSocket client (this process, the `websockets`
package) subscribed to the four state topics, whose frames it counts.
"""

import json
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import threading
import time

from rotor_impact_sim.bench.process_usage import cpu_seconds
from rotor_impact_sim.core.processes import isolated_environment, spawn, stop_node
from rotor_impact_sim.interface import topics

START_TIMEOUT = 60.0  # s; the first start may compile the model
SETTLE = 1.0  # s after subscribing before the measurement starts
SUBPROTOCOL = 'foxglove.sdk.v1'


def _wait_for(path: Path, pattern: str, process) -> re.Match:
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline and process.poll() is None:
        found = re.search(pattern, path.read_text(errors='replace'))
        if found:
            return found
        time.sleep(0.1)
    raise RuntimeError(f'{path.name}: no {pattern!r} within {START_TIMEOUT:g} s:\n'
                       + path.read_text(errors='replace'))


def _shares(processes: dict, seconds: float) -> dict:
    """Return {name: CPU share of one core} of each process over `seconds` of wall clock."""
    start = {name: cpu_seconds(process.pid) for name, process in processes.items()}
    began = time.monotonic()
    time.sleep(seconds)
    wall = time.monotonic() - began
    return {name: (cpu_seconds(process.pid) - start[name]) / wall
            for name, process in processes.items()}


class _Subscriber:
    """One Foxglove client subscribed to topics, counting the frames it receives."""

    def __init__(self, url: str, wanted):
        from websockets.sync.client import connect
        self.connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10)
        self.frames = 0
        channels = {}
        deadline = time.monotonic() + START_TIMEOUT
        while not set(wanted) <= set(channels):
            message = json.loads(self.connection.recv(
                timeout=max(0.0, deadline - time.monotonic())))
            if message['op'] == 'advertise':
                channels.update({c['topic']: c['id'] for c in message['channels']})
        self.connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': number, 'channelId': channels[topic]} for number, topic in enumerate(wanted)]}))
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        from websockets.exceptions import ConnectionClosed
        try:
            for message in self.connection:
                if isinstance(message, bytes):
                    self.frames += 1
        except ConnectionClosed:
            pass

    def close(self) -> None:
        self.connection.close()
        self._reader.join(timeout=5.0)


def bench_foxglove(duration: float = 10.0) -> bool:
    """Measure the relay's CPU idle and with one client on the four states; print both."""
    try:
        import websockets  # noqa: F401 (the client of this benchmark)
    except ImportError:
        print("foxglove: needs the websockets package (pip install 'rotor_impact_sim[bench]')")
        return False
    environment = isolated_environment()
    directory = Path(tempfile.mkdtemp(prefix='rotor_foxglove_bench.'))
    processes = {}
    try:
        for name, module, parameters in (
                ('simulator', 'rotor_impact_sim.nodes.simulator', ['duration:=0.0']),
                ('relay', 'rotor_impact_sim.nodes.foxglove_relay', ['port:=0'])):
            argv = [sys.executable, '-m', module, '--ros-args']
            for parameter in parameters:
                argv += ['-p', parameter]
            with open(directory / f'{name}.log', 'w') as log:
                processes[name] = spawn(argv, env=environment, stdout=log,
                                        stderr=subprocess.STDOUT)
        url = _wait_for(directory / 'relay.log', r'server at (ws://\S+:\d+)',
                        processes['relay']).group(1)
        state_topics = ['/' + name for name in topics.STATE_TOPICS.values()]
        for topic in state_topics:
            _wait_for(directory / 'relay.log', f'advertising {re.escape(topic)} ',
                      processes['relay'])
        _wait_for(directory / 'simulator.log', 'running:', processes['simulator'])
        idle = _shares(processes, duration)
        subscriber = _Subscriber(url, state_topics)
        try:
            time.sleep(SETTLE)
            counted = subscriber.frames
            streaming = _shares(processes, duration)
            rate = (subscriber.frames - counted) / duration
        finally:
            subscriber.close()
    finally:
        for process in processes.values():
            stop_node(process)
    print(f'foxglove: relay and simulator (1 kHz, real time), CPU in % of one core over '
          f'{duration:g} s each')
    print(f'  no client:                           relay {idle["relay"] * 100:5.1f} %, '
          f'simulator {idle["simulator"] * 100:5.1f} %')
    print(f'  one client on the four 1-kHz states: relay {streaming["relay"] * 100:5.1f} %, '
          f'simulator {streaming["simulator"] * 100:5.1f} %; {rate:.0f} messages/s delivered '
          f'(nominal {len(state_topics) * 1000}; the simulator skips ticks when it is late)')
    if idle['relay'] > 0:
        print(f'  the relay idle costs {idle["relay"] / streaming["relay"] * 100:.1f} % of what '
              'it costs streaming')
    return True
