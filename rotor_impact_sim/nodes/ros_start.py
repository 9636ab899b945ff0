"""The start and the very end of every node process of the package.

At the start, rclpy.init's refusals said plainly; at the end, stop signals that can no longer
kill a process that is ending.

Kept apart from node_main (the simulator's and the controller's life) so that the recorder
and replay, which start here too, do not load the model's package.
"""

import re
import signal
import sys
from typing import Callable, Iterable, Sequence, Tuple

import rclpy
from rclpy.signals import SignalHandlerOptions
from rotor_impact_sim.core.command_line import EXIT_USAGE, ros_argument_values
from rotor_impact_sim.core.config import check_regular_file, SpecialFileError
from rotor_impact_sim.interface.scheduling_parameters import schedule_process
from rotor_impact_sim.nodes.node_help import check_command_line, Declaration

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

# Where in rcl's C sources an error was raised: of no use to the person who gave the argument.
_RCL_SOURCE_LOCATION = re.compile(r',? at /\S+:\d+')


def rcl_error_text(error: Exception) -> str:
    """Return the first line of an error that rcl raised, without rcl's source locations."""
    lines = str(error).splitlines() or ['']
    return _RCL_SOURCE_LOCATION.sub('', lines[0]).rstrip(':')


class RosArgumentError(ValueError):
    """rclpy refused the process's ROS arguments (--ros-args ...); the message says which."""


def init_ros(args, **init_options) -> None:
    """rclpy.init(args=args, **init_options); a refusal raises RosArgumentError naming it.

    rcl refuses a malformed or missing --params-file, a bad -p or -r rule and the like with an
    RCLError that names the argument and the line, but nothing prints it unless the caller
    does; this turns it into one sentence without rcl's source locations. A --params-file
    that is not a regular file is refused before rcl opens it: a FIFO would hold rcl's open
    for ever, deaf to SIGINT and SIGTERM.
    """
    for path in ros_argument_values(args, ('--params-file',)):
        try:
            check_regular_file(path)
        except SpecialFileError as error:
            raise RosArgumentError(f'invalid ROS arguments: --params-file {error}') from None
        except OSError:
            pass  # a missing or unreadable file is rcl's to name
    try:
        rclpy.init(args=args, **init_options)
    except RuntimeError as error:  # rclpy's RCLError, which rclpy does not export
        text = _RCL_SOURCE_LOCATION.sub('', str(error))
        text = text.removeprefix('failed to initialize rcl: ')
        text = text.removesuffix('. Error: error not set')
        raise RosArgumentError(f'invalid ROS arguments: {text}') from None


class StopRequest:
    """The Python handler of SIGINT and SIGTERM: notes the signal.

    With interrupt_start, a stop signal before started() also raises KeyboardInterrupt, so
    that a start that takes seconds (rclpy, the node, the first numba compile) ends at once
    rather than when it is done. Every signal until then raises: one that lands in a
    finaliser (numba's compiler has them) is ignored by Python, and the next one must still
    end the start. Whoever catches the interrupt calls started(), so that no later signal
    raises inside the teardown that follows.
    """

    def __init__(self, interrupt_start: bool = False):
        self.signal = None  # the last stop signal received, if any
        self._interrupting = interrupt_start

    def __call__(self, signum, frame):
        self.signal = signum
        if self._interrupting:
            raise KeyboardInterrupt

    def started(self) -> None:
        """From now on only note the signals: the run ends itself on them."""
        self._interrupting = False

    def install(self) -> dict:
        """Become the handler of the stop signals; return the handlers it replaced."""
        return {signum: signal.signal(signum, self) for signum in STOP_SIGNALS}


def ignore_stop_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on: for the end of a process, after rclpy's.

    Under `ros2 launch` stop signals keep coming while a node ends. Python resets the signals
    it handles to their default action (death, exit code -2) while it finalises, but leaves
    ignored ones ignored; a process that has shut rclpy down has nothing left to stop.
    """
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def run_own_loop(name: str, build: Callable, stop: StopRequest, args=None,
                 refusals: Sequence[Tuple[tuple, str, int]] = (),
                 *, summary: str, declarations: Callable[[], Iterable[Declaration]]) -> int:
    """Run a node that owns its loop, as the recorder and the Foxglove relay do; exit code.

    The stop signals go to `stop` (installed here, before rclpy, which gets none of them);
    build() makes the node, node.run(stop) returns the exit code, node.close() releases what
    must go while rclpy lives. refusals: (exception classes, prefix, exit code) for what
    build() may raise: one line '[name] <prefix><error>' and that code. ROS arguments that rcl
    refuses are exit code 2. summary, declarations: for --help, as in node_main.run_node.
    """
    ended = check_command_line(name, args, summary, declarations)
    if ended is not None:
        return ended
    stop.install()
    try:
        init_ros(sys.argv if args is None else args,
                 signal_handler_options=SignalHandlerOptions.NO)
    except RosArgumentError as error:
        print(f'[{name}] {error}', file=sys.stderr, flush=True)
        return EXIT_USAGE
    node = None
    try:
        try:
            node = build()
        except tuple(c for classes, _, _ in refusals for c in classes) as error:
            prefix, code = next((prefix, code) for classes, prefix, code in refusals
                                if isinstance(error, classes))
            print(f'[{name}] {prefix}{error}', file=sys.stderr, flush=True)
            return code
        schedule_process(node)
        return node.run(stop)
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_stop_signals()
