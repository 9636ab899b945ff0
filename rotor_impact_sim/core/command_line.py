"""One error path for every command-line entry point of the package, and their shared types.

Bad input is each tool's to name (exit 2, EXIT_USAGE). What escapes a tool is handled here
alike for all: Ctrl-C that the tool did not handle ends with one line and exit 130, and an
unexpected error with one line naming it and exit 1, without a traceback unless the user
asks for one (--debug where a tool has it, or ROTOR_IMPACT_DEBUG=1 for any).
"""

import argparse
import functools
import os
from pathlib import Path
import sys
from typing import Callable, List, Optional, Protocol, Sequence

DEBUG_VARIABLE = 'ROTOR_IMPACT_DEBUG'
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it
EXIT_STOPPED = 0  # a node's or the twin's Ctrl-C: the normal way to end it, as launch expects


class ToolMain(Protocol):
    """A tool's main: its arguments (None: the process's own) -> its exit code."""

    def __call__(self, argv: Optional[List[str]] = None) -> int:
        """Run the tool."""


def path_argument(text: str) -> Path:
    """Return text as a Path for argparse; refuse the empty string.

    Path('') is the working directory: an empty --docs or --out would write there unasked.
    """
    if not text:
        raise argparse.ArgumentTypeError("an empty path (give '.' for the working directory)")
    return Path(text)


def without_ros_arguments(argv: Sequence[str]) -> List[str]:
    """Return argv without its --ros-args ... [--] sections, which are rcl's to read."""
    result = []
    inside = False
    for argument in argv:
        if argument == '--ros-args':
            inside = True
        elif inside and argument == '--':
            inside = False
        elif not inside:
            result.append(argument)
    return result


def ros_argument_values(args: Optional[List[str]], flags: tuple) -> List[str]:
    """Return the values after any of `flags` inside the --ros-args ... [--] parts of args."""
    args = sys.argv if args is None else args
    values, inside, expecting = [], False, False
    for argument in args:
        if argument == '--ros-args':
            inside, expecting = True, False
        elif argument == '--' and inside:
            inside = False
        elif inside and expecting:
            values.append(argument)
            expecting = False
        elif inside:
            expecting = argument in flags
    return values


def debug_requested(argv: Optional[Sequence[str]] = None) -> bool:
    """Whether a traceback was asked for: ROTOR_IMPACT_DEBUG=1 or --debug among argv."""
    argv = sys.argv[1:] if argv is None else argv
    return os.environ.get(DEBUG_VARIABLE, '') not in ('', '0') or '--debug' in argv


def internal_error_line(name: str, error: BaseException) -> str:
    """Return the one line that reports an unexpected error of a tool."""
    return (f'{name}: internal error: {type(error).__name__}: {error} '
            f'(set {DEBUG_VARIABLE}=1 for the traceback)')


def entry_point(name: str, interrupted: int = EXIT_INTERRUPTED
                ) -> Callable[[Callable[[Optional[List[str]]], int]], ToolMain]:
    """Decorate a tool's main(argv=None) -> exit code with the shared error path.

    interrupted: the exit code of a Ctrl-C the tool did not handle (EXIT_STOPPED for the nodes
    and the twin, whose own handlers are not installed yet in the first moments).
    """
    def decorate(main: Callable[[Optional[List[str]]], int]) -> ToolMain:
        @functools.wraps(main)
        def guarded(argv: Optional[List[str]] = None) -> int:
            try:
                return main(argv)
            except KeyboardInterrupt:
                print(f'\n{name}: interrupted', file=sys.stderr)
                return interrupted
            except Exception as error:
                if debug_requested(argv):
                    raise
                print(internal_error_line(name, error), file=sys.stderr)
                return EXIT_INTERNAL
        return guarded
    return decorate
