"""The life of a node process, shared by the simulator's and the controller's main().

Start-up, a refused configuration (exit code 2, one fatal line naming the problem), the run,
and the end: Ctrl-C or SIGTERM is a normal end (exit code 0), and whatever happens the
executor, the node and the context are taken down in that order.

Once the node runs, a stop signal never raises. Under `ros2 launch` a node gets SIGINT twice,
from the terminal's process group and from launch, and a KeyboardInterrupt raised by the second
one inside the teardown would end in a traceback and a non-zero exit code. So the Python
handler of SIGINT and SIGTERM only notes the request: rclpy's own handler, which runs first,
shuts the context down, and that ends the run (ExternalShutdownException) however many signals
follow. While the node starts (rclpy, the node, `prepare`: the simulator's first numba
compile, seconds on a loaded machine) the first stop signal raises KeyboardInterrupt, so that
the start ends at once and the teardown runs as after any stop.
"""

from contextlib import contextmanager
import threading
from typing import Callable, Iterable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rotor_impact_sim.core.command_line import (debug_requested, EXIT_INTERNAL, EXIT_USAGE,
                                                internal_error_line)
from rotor_impact_sim.interface.parameter_checks import type_hint, warn_about_unknown_overrides
from rotor_impact_sim.interface.scheduling_parameters import schedule_process
from rotor_impact_sim.nodes.node_help import check_command_line, Declaration
from rotor_impact_sim.nodes.ros_start import (ignore_stop_signals, init_ros, RosArgumentError,
                                              StopRequest)

EXIT_CONFIGURATION = EXIT_USAGE  # a refused configuration is bad input


@contextmanager
def destroyed_on_failure(node):
    """Destroy node if the block (the rest of its constructor) raises, then re-raise.

    A node refused at start-up is then torn down while its context still lives, not by the
    garbage collector after rclpy has shut down.
    """
    try:
        yield
    except BaseException:
        node.destroy_node()
        raise


START_POLL = 0.05  # s between two looks of the main thread at a start running in another


def run_interruptibly(work: Callable, node) -> None:
    """Run work(node) in a thread of its own while this, the main thread, waits for it.

    Python runs signal handlers in the main thread only, between two of its instructions: in
    numba's compiler, a KeyboardInterrupt would be raised inside its callbacks and finalisers,
    which print it and go on, and a long call into LLVM would hold it back for seconds. Waiting
    here, the main thread takes a stop signal at once and leaves the work to end with the
    process (its thread is a daemon).
    """
    failure = []
    done = threading.Event()

    def target():
        try:
            work(node)
        except BaseException as error:  # noqa: B902 -- re-raised in the main thread
            failure.append(error)
        finally:
            done.set()

    threading.Thread(target=target, name='start', daemon=True).start()
    while not done.wait(START_POLL):
        pass
    if failure:
        raise failure[0]


def run_node(name, build, run, close=None, args=None, number_example='0.006',
             executor_class=SingleThreadedExecutor, prepare=None,
             *, summary: str, declarations: Callable[[], Iterable[Declaration]]):
    """Build a node with build(), run(node, executor) -> exit code; return the exit code.

    close(node) -> exit code, if given, runs at the end whatever happened (the simulator
    stops its thread there) and its result is the exit code, unless an unexpected error
    ended the run: that is one fatal line and exit code 1 (command_line).
    number_example: a value of the node's own to show in the hint when a floating-point
    parameter was given the wrong type.
    executor_class: what serves the node, called without arguments (the controller's is
    rclpy.experimental.EventsExecutor).
    prepare(node), if given, runs after build() and before the process is scheduled as the
    node's scheduling parameters say (scheduling_parameters.schedule_process): work that is
    not paced, such as the simulator's compile, must not run real-time.
    A stop signal ends the start (build, prepare) at once.
    summary, declarations: what the node is and the parameters it declares, for --help
    (node_help, which also refuses what is neither a ROS argument nor an option).
    """
    ended = check_command_line(name, args, summary, declarations)
    if ended is not None:
        return ended
    node = None
    executor = None
    exit_code = 0
    stop_request = StopRequest(interrupt_start=True)
    stop_request.install()
    try:
        try:
            init_ros(args)
        except RosArgumentError as error:
            rclpy.logging.get_logger(name).fatal(str(error))
            return EXIT_CONFIGURATION
        if stop_request.signal is not None:
            return 0  # stopped before rclpy was there to end the run
        try:
            node = build()
        except (ValueError, ParameterException) as error:
            if not rclpy.ok():
                return 0  # a signal arrived during start-up; the error is a consequence
            hint = ''
            if isinstance(error, InvalidParameterTypeException):
                hint = type_hint(error, number_example)
            rclpy.logging.get_logger(name).fatal(f'invalid configuration: {error}{hint}')
            return EXIT_CONFIGURATION
        warn_about_unknown_overrides(node, args)
        # The executor exists before the run, so that a signal during a long start (the
        # simulator's warm-up) ends in ExternalShutdownException rather than in a half-built
        # executor.
        executor = executor_class()
        executor.add_node(node)
        if prepare is not None:
            run_interruptibly(prepare, node)
        schedule_process(node)
        stop_request.started()
        exit_code = run(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # Ctrl-C or SIGTERM: a normal way to end
    except Exception as error:
        # rclpy's signal handler shuts the context down from its own thread. If that happens
        # while the node is being built or just before the executor builds its wait set, rclpy
        # raises RCLError ("context is not valid") instead of ExternalShutdownException. That
        # is the same normal end; anything else is a failure.
        if rclpy.ok():
            if debug_requested(args):
                raise
            rclpy.logging.get_logger(name).fatal(internal_error_line(name, error))
            exit_code = EXIT_INTERNAL
    finally:
        stop_request.started()  # no signal may raise inside the teardown
        if executor is not None:
            # Now, not in its finaliser: after the context is gone that raises (and prints
            # "Exception ignored ... InvalidHandle").
            try:
                executor.shutdown()
            except Exception:  # the node's own end below must still run
                pass
        if node is not None:
            if close is not None:
                closed = close(node)
                exit_code = exit_code if exit_code == EXIT_INTERNAL else closed
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_stop_signals()
    return exit_code
