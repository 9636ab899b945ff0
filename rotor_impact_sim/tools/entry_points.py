"""The console scripts: each tool is imported only once Ctrl-C can end it cleanly.

A tool's module imports numpy, numba, rclpy and the rest before its main() runs; that takes
seconds (more on a loaded machine), and a Ctrl-C then would end the program in a
KeyboardInterrupt traceback. Here only the standard library is loaded first, and a Ctrl-C
during the import ends the program at once as the tool would have: the nodes and
rotor-impact-twin with exit code 0 (EXIT_STOPPED, SIGTERM alike), the offline tools with one
line and exit code 130 (EXIT_INTERRUPTED).

It ends with os._exit, not by raising: a KeyboardInterrupt raised at any point of an import
leaves that module half made (a library's threads, its atexit handlers, its C state), and
finalising such an interpreter can abort it (rc 134). Nothing is open yet to be lost: the
tools open their files and rclpy only in main(), which takes the signals over.

rotor-impact-twin starts its nodes the same way, `python -m rotor_impact_sim.tools.entry_points
<module> --ros-args ...`, with SIGINT ignored until here (a Ctrl-C in the interpreter's own
start would be a traceback).
"""

import importlib
import os
import signal
import sys
from typing import Callable

from rotor_impact_sim.core.command_line import EXIT_INTERRUPTED, EXIT_STOPPED


def run_tool(module: str, name: str, interrupted: int = EXIT_INTERRUPTED,
             even_if_ignored: bool = False) -> int:
    """Import module, return its main()'s exit code; `interrupted` for a Ctrl-C while importing.

    A SIGINT the process was started ignoring stays ignored, unless even_if_ignored.
    """
    line = f'\n{name}: interrupted while starting\n'.encode()

    def end_now(signum, frame):
        os.write(sys.stderr.fileno(), line)  # not print: the import may hold stderr's lock
        os._exit(interrupted)

    stop_signals = [signal.SIGINT] + ([signal.SIGTERM] if interrupted == EXIT_STOPPED else [])
    previous = {}
    for signum in stop_signals:
        if even_if_ignored or signal.getsignal(signum) is not signal.SIG_IGN:
            previous[signum] = signal.signal(signum, end_now)
    try:
        main: Callable[[], int] = importlib.import_module(module).main
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    try:
        code = main()
    except KeyboardInterrupt:  # in the moment before main() took the signals over
        os.write(sys.stderr.fileno(), line)
        code = interrupted
    # The work is done. Python gives the signals back their default action while it
    # finalises, and a Ctrl-C then would end the process by the signal (exit code -2) instead
    # of with the tool's exit code.
    for signum in stop_signals:
        signal.signal(signum, signal.SIG_IGN)
    return code


def node_module(argv: list) -> int:
    """Run the node module argv[1] with the arguments after it (the twin's children)."""
    module = argv[1]
    sys.argv = [module] + argv[2:]
    return run_tool(module, module.rsplit('.', 1)[-1].removesuffix('_node'), EXIT_STOPPED,
                    even_if_ignored=True)


def simulator() -> int:
    """Run the simulator node (`ros2 run rotor_impact_sim simulator`)."""
    return run_tool('rotor_impact_sim.nodes.simulator', 'simulator', EXIT_STOPPED)


def controller() -> int:
    """Run the controller node."""
    return run_tool('rotor_impact_sim.nodes.controller', 'controller', EXIT_STOPPED)


def recorder() -> int:
    """Run the recorder node."""
    return run_tool('rotor_impact_sim.nodes.recorder', 'recorder', EXIT_STOPPED)


def replay() -> int:
    """Run the replay node."""
    return run_tool('rotor_impact_sim.nodes.replay', 'replay', EXIT_STOPPED)


def foxglove_relay() -> int:
    """Run the Foxglove relay node."""
    return run_tool('rotor_impact_sim.nodes.foxglove_relay', 'foxglove_relay', EXIT_STOPPED)


def shadow() -> int:
    """Run the shadow node."""
    return run_tool('rotor_impact_sim.nodes.shadow', 'shadow', EXIT_STOPPED)


def twin() -> int:
    """Run rotor-impact-twin."""
    return run_tool('rotor_impact_sim.tools.twin', 'rotor-impact-twin', EXIT_STOPPED)


def bench() -> int:
    """Run rotor-impact-bench."""
    return run_tool('rotor_impact_sim.bench.core', 'rotor-impact-bench')


def analyze() -> int:
    """Run analyze."""
    return run_tool('rotor_impact_sim.studies.cli', 'analyze')


def bag_repair() -> int:
    """Run rotor-impact-bag-repair."""
    return run_tool('rotor_impact_sim.bag.repair', 'rotor-impact-bag-repair')


def foxglove_layout() -> int:
    """Run rotor-impact-foxglove-layout."""
    return run_tool('rotor_impact_sim.tools.foxglove_layout', 'rotor-impact-foxglove-layout')


if __name__ == '__main__':
    sys.exit(node_module(sys.argv))
