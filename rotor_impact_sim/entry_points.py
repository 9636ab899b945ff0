"""The console scripts: each tool is imported only once Ctrl-C can end it cleanly.

A tool's module imports numpy, numba, rclpy and the rest before its main() runs; that takes
seconds, and a Ctrl-C then would end the program in a KeyboardInterrupt traceback. Here only
the standard library is loaded first, and a Ctrl-C during the import ends the program as the
tool would have: the nodes and rotor-impact-twin with exit code 0 (EXIT_STOPPED), the offline
tools with one line and exit code 130 (EXIT_INTERRUPTED).
"""

import importlib
import sys
from typing import Callable

from .command_line import EXIT_INTERRUPTED, EXIT_STOPPED


def run_tool(module: str, name: str, interrupted: int = EXIT_INTERRUPTED) -> int:
    """Import module, return its main()'s exit code; `interrupted` for a Ctrl-C while importing."""
    try:
        main: Callable[[], int] = importlib.import_module(module).main
    except KeyboardInterrupt:
        print(f'\n{name}: interrupted while starting', file=sys.stderr)
        return interrupted
    return main()


def simulator() -> int:
    """Run the simulator node (`ros2 run rotor_impact_sim simulator`)."""
    return run_tool('rotor_impact_sim.simulator_node', 'simulator', EXIT_STOPPED)


def controller() -> int:
    """Run the controller node."""
    return run_tool('rotor_impact_sim.controller_node', 'controller', EXIT_STOPPED)


def recorder() -> int:
    """Run the recorder node."""
    return run_tool('rotor_impact_sim.recorder_node', 'recorder', EXIT_STOPPED)


def replay() -> int:
    """Run the replay node."""
    return run_tool('rotor_impact_sim.replay_node', 'replay', EXIT_STOPPED)


def foxglove_relay() -> int:
    """Run the Foxglove relay node."""
    return run_tool('rotor_impact_sim.foxglove_relay_node', 'foxglove_relay', EXIT_STOPPED)


def twin() -> int:
    """Run rotor-impact-twin."""
    return run_tool('rotor_impact_sim.twin', 'rotor-impact-twin', EXIT_STOPPED)


def bench() -> int:
    """Run rotor-impact-bench."""
    return run_tool('rotor_impact_sim.benchmark', 'rotor-impact-bench')


def analyze() -> int:
    """Run analyze."""
    return run_tool('rotor_impact_sim.analysis.cli', 'analyze')


def bag_repair() -> int:
    """Run rotor-impact-bag-repair."""
    return run_tool('rotor_impact_sim.bag.repair', 'rotor-impact-bag-repair')


def foxglove_layout() -> int:
    """Run rotor-impact-foxglove-layout."""
    return run_tool('rotor_impact_sim.foxglove_layout', 'rotor-impact-foxglove-layout')
