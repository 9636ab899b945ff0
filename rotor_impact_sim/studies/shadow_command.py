"""`analyze shadow BAG`: the shadow's drift detection on a recording of a machine.

    analyze shadow runs/machine --namespace /machine1 --params config/params.yaml

The machine's baseplate/state, rotor/state, casing/state and clearance/state are read in the
bag's log order and handed, one message at a time, to the same shadow.follower.Follower the
shadow node feeds from its subscriptions; the attribution runs where the node's worker would
run it, on the same samples. So the shadow node following a replay of the bag reports what
this command reports. The model is --params and the model options, as the other commands
(and the simulator) read them.

It prints when the machine drifted and what most likely changed (or that it did not), and
writes summary.json into --out (default results/shadow) with the keys of the node's
diagnostics. Exit codes: 0 when the recording was followed to its end, drift or not (a drift
is a finding, not a failure: summary.json and the report say which); 2 bad input (no bag,
not the machine's topics, an unusable model); 1 a file that could not be written.
"""

import argparse
import json
import math
from pathlib import Path
import sys

from rotor_impact_sim.bag import BagReader
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.interface.codec import CdrError, decode_float64_multi_array, OneJointState
from rotor_impact_sim.shadow.follower import BASEPLATE, CASING, Follower, ROTOR, status_values
from rotor_impact_sim.shadow.tracker import Shadow, WARN
from rotor_impact_sim.studies.output import prepare_directory

PARTS = {BASEPLATE: conv.BASEPLATE, ROTOR: conv.ROTOR, CASING: conv.CASING}


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the `shadow` subcommand to analyze's subparsers; return its parser."""
    parser = sub.add_parser(
        'shadow', allow_abbrev=False,
        help="the shadow's drift detection on a recording of a machine: when, and what drifted")
    parser.add_argument('bag', help="bag directory or .mcap file with the machine's topics")
    parser.add_argument('--namespace', default='/',
                        help="the machine's namespace in the bag (default /)")
    parser.add_argument('--out', type=Path, help='output folder (default results/shadow)')
    parser.add_argument('--debug', action='store_true',
                        help='show the traceback of an error, not only its message')
    return parser


def machine_topics(namespace: str) -> dict:
    """Return {fully qualified topic: part or 'clearance'} of the machine in namespace."""
    prefix = topics.absolute_namespace(namespace).rstrip('/')
    names = {f'{prefix}/{topics.STATE_TOPICS[joint]}': part for part, joint in PARTS.items()}
    names[f'{prefix}/{topics.CLEARANCE_STATE}'] = 'clearance'
    return names


def follow_bag(path, namespace: str, params: ModelParameters) -> tuple:
    """Feed the machine's messages of the bag to a Follower; (it, unusable messages).

    ValueError names bad input (no bag, not the machine's topics).
    """
    wanted = machine_topics(namespace)
    with BagReader(path) as bag:
        missing = [name for name, part in wanted.items()
                   if part != 'clearance' and not (name in bag.topics
                                                   and bag.topics[name].message_count)]
        if missing:
            held = ', '.join(sorted(bag.topics)) or 'none'
            raise ValueError(f'{path}: no messages on {", ".join(missing)} (the bag holds '
                             f'{held}); --namespace names the machine')
        follower = Follower(Shadow(params, defer_attribution=True))
        codecs = {part: OneJointState(joint) for part, joint in PARTS.items()}
        unusable = 0
        for message in bag.messages(wanted):
            part = wanted[message.topic]
            try:
                if part == 'clearance':
                    values = decode_float64_multi_array(message.data)
                    follower.clearances(values[0], values[1] if len(values) > 1 else values[0])
                    continue
                stamp, position, velocity, _ = codecs[part].decode(message.data)
            except (CdrError, IndexError, ValueError):
                unusable += 1  # as the node: a message it cannot use is counted, not fatal
                continue
            follower.state(part, stamp, position, velocity)
            job = follower.take_job()
            if job is not None:
                follower.shadow.take_attribution(job, job.run())
    return follower, unusable


def report(follower: Follower, unusable: int, path) -> dict:
    """Return the summary (the node's diagnostic keys and the counts) of a followed bag."""
    shadow = follower.shadow
    status = shadow.status()
    summary = {'bag': str(path), 'level': status.level, 'drift': status.level == WARN,
               **status_values(status), 'samples': follower.samples,
               'incomplete_samples': follower.incomplete, 'stale': shadow.stale,
               'observer_restarts': shadow.restarts, 'restarts': follower.restarts,
               'unusable_messages': unusable,
               'followed_until_s': shadow.t if follower.samples else None}
    return {key: (None if isinstance(value, float) and math.isnan(value) else value)
            for key, value in summary.items()}


def run(args: argparse.Namespace, params: ModelParameters) -> int:
    """Follow the bag, print the report, write summary.json; return the exit code (0)."""
    out = args.out or Path('results') / 'shadow'
    prepare_directory(out)
    follower, unusable = follow_bag(args.bag, args.namespace, params)
    summary = report(follower, unusable, args.bag)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    print(f'{args.bag}: {summary["samples"]} samples followed to t = '
          f'{summary["followed_until_s"] or 0.0:.3f} s ({summary["incomplete_samples"]} '
          f'incomplete, {summary["stale"]} stale)')
    if summary['drift']:
        print(f'drift detected at t = {summary["detection_time_s"]:.3f} s (statistic above '
              f'{summary["threshold"]:.4g}; change estimated at t = '
              f'{summary["change_time_s"]:.3f} s)')
        print('most likely changed: ' + (summary['estimate'] or 'not attributed (the recording '
                                         'ends before the attribution window is complete)'))
    else:
        print(f'no drift: the statistic is {summary["statistic"]:.4g}, the threshold '
              f'{summary["threshold"]:.4g}' + (' (still settling at the end)'
                                               if summary['level'] != 'OK' else ''))
    print(f'wrote {out}/summary.json', file=sys.stderr)
    return 0
