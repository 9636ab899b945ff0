"""`rotor-impact-foxglove-layout`: the shipped Foxglove layout, for a twin in any namespace.

    rotor-impact-foxglove-layout --namespace machine1 --output machine1_layout.json
    rotor-impact-foxglove-layout > layout.json          # the root namespace: the file as shipped

config/foxglove_layout.json names the topics of a twin in the root namespace. A twin started
in a namespace publishes its own topics under it (topics.py: relative names), while
/diagnostics and /clock stay where they are. This rewrites every name of a twin topic in the
layout, in its panels and in its user script's source alike, to the namespace's:
`/casing/state.position[0]` becomes `/machine1/casing/state.position[0]` and the controller's
`/controller/excitation_frequency` becomes `/machine1/controller/excitation_frequency`.
A name counts only where it stands alone (a whole string, or one followed by a message path,
or quoted in the script), so panel titles and the user script's output topic are left alone.

Exit codes: 0 written; 2 bad usage (an invalid namespace, an output file that exists: it is
never overwritten).
"""

import argparse
import json
import re
import sys
from typing import Any

from rotor_impact_sim.core.command_line import entry_point, EXIT_USAGE
from rotor_impact_sim.core.config import share_file
from rotor_impact_sim.interface import topics

LAYOUT_FILE = 'config/foxglove_layout.json'
# The twin's names relative to its namespace, as the layout writes them in the root namespace.
RELATIVE_TOPICS = tuple(sorted(
    {'/' + name for name in topics.STATE_TOPICS.values()}
    | {'/' + name for name in (topics.JOINT_STATES, topics.CLEARANCE_STATE,
                               topics.CLEARANCE_COMMAND, topics.SCENE_MARKERS,
                               topics.CASING_P2P)}
    | {f'/{topics.CONTROLLER_NODE}/' + topics.EXCITATION_ESTIMATE.removeprefix('~/')}))
# A topic name alone: not inside a longer name, and ended by the string, a message path
# ('.' or '['), a quote or a space.
_TOPIC_NAME = re.compile(r'(?<![\w/])(' + '|'.join(map(re.escape, RELATIVE_TOPICS))
                         + r')(?=$|[.\["\' ])')


def normalised_namespace(namespace: str) -> str:
    """Return the absolute form of a ROS namespace ('' and '/' are the root: '/').

    Raises ValueError naming the problem for a namespace ROS would refuse.
    """
    try:
        return topics.absolute_namespace(namespace.strip().strip('/'))
    except ValueError as error:
        raise ValueError(f'invalid namespace {namespace!r}: {error}') from None


def shipped_layout() -> dict:
    """Return the layout as shipped (the root namespace's)."""
    return json.loads(share_file(LAYOUT_FILE).read_text(encoding='utf-8'))


def layout_for(namespace: str, layout: Any = None) -> Any:
    """Return `layout` (default: the shipped one) for a twin in `namespace`.

    Every string and every key is rewritten, so the 3D panel's topic keys, the plots' message
    paths and the user script's source all follow. Raises ValueError for a bad namespace.
    """
    prefix = normalised_namespace(namespace).rstrip('/')
    layout = shipped_layout() if layout is None else layout
    if not prefix:
        return layout

    def moved(text):
        return _TOPIC_NAME.sub(lambda match: prefix + match.group(1), text)

    def rewrite(value):
        if isinstance(value, str):
            return moved(value)
        if isinstance(value, dict):
            return {moved(key): rewrite(item) for key, item in value.items()}
        if isinstance(value, list):
            return [rewrite(item) for item in value]
        return value

    return rewrite(layout)


def parse_arguments(argv=None) -> argparse.Namespace:
    """Parse the command line; exits 2 on bad usage."""
    parser = argparse.ArgumentParser(
        prog='rotor-impact-foxglove-layout', allow_abbrev=False,
        description="The twin's Foxglove layout for a namespace (default: the root).")
    parser.add_argument('--namespace', default='',
                        help="the twin's ROS namespace, as given to rotor-impact-twin "
                        '--namespace or __ns (default: the root namespace)')
    parser.add_argument('--output', default=None,
                        help='file to write (refused if it exists; default: standard output)')
    return parser.parse_args(argv)


@entry_point('rotor-impact-foxglove-layout')
def main(argv=None) -> int:
    """Write the layout for the namespace; return the exit code."""
    options = parse_arguments(argv)
    try:
        text = json.dumps(layout_for(options.namespace), indent=2) + '\n'
    except ValueError as error:
        print(f'rotor-impact-foxglove-layout: {error}', file=sys.stderr)
        return EXIT_USAGE
    if options.output is None:
        sys.stdout.write(text)
        return 0
    try:
        with open(options.output, 'x', encoding='utf-8') as output:
            output.write(text)
    except FileExistsError:
        print(f'rotor-impact-foxglove-layout: {options.output} exists; not overwriting it',
              file=sys.stderr)
        return EXIT_USAGE
    except OSError as error:
        print(f'rotor-impact-foxglove-layout: cannot write {options.output}: '
              f'{error.strerror or error}', file=sys.stderr)
        return EXIT_USAGE
    return 0


if __name__ == '__main__':
    sys.exit(main())
