"""Recorded sensor_msgs/JointState topics as numpy arrays, for the analysis tools (no ROS).

    from rotor_impact_sim.bag import read_joint_states
    states = read_joint_states('run_2026_01_01')           # {topic: JointStateSeries}
    casing = states['/casing/state'].joint('casing')       # JointSeries
    casing.t, casing.position, casing.velocity, casing.effort   # 1-D float64 arrays

t is the header stamp in seconds (for the simulator: simulated time); log_time the receive time
in ns. A field a message leaves empty (JointState allows that) is NaN in its row. Messages are
decoded straight from their CDR bytes by rotor_impact_sim.interface.codec.decode_joint_state, the
project's one JointState decoder (plain CDR, XCDR1, as ROS 2 middlewares write it, in either
byte order); a message it refuses (CdrError) is counted as undecodable and skipped.
"""

from dataclasses import dataclass
import os
from pathlib import Path
from typing import Collection, Sequence

import numpy as np
from numpy.typing import NDArray

from rotor_impact_sim.bag.reader import BagReader
from rotor_impact_sim.interface.codec import CdrError, decode_joint_state, JointStateFields

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'


@dataclass
class JointSeries:
    """One joint over time; arrays of equal length."""

    topic: str
    name: str
    t: NDArray[np.float64]  # header stamp [s]
    log_time: NDArray[np.int64]  # receive time [ns since the epoch]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]


@dataclass
class JointStateSeries:
    """A JointState topic over time: rows = messages, columns = joints (joint_names)."""

    topic: str
    joint_names: tuple[str, ...]
    t: NDArray[np.float64]  # header stamp [s]
    log_time: NDArray[np.int64]  # receive time [ns]
    position: NDArray[np.float64]  # shape (messages, joints), NaN where a message has no value
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    undecodable: int = 0  # messages skipped because their bytes were not a JointState

    def joint(self, name: str) -> JointSeries:
        """Return one joint's series (KeyError naming the joints if it is not there)."""
        try:
            column = self.joint_names.index(name)
        except ValueError:
            raise KeyError(f'{self.topic} has no joint {name!r}; joints: '
                           f'{", ".join(self.joint_names)}') from None
        return JointSeries(self.topic, name, self.t, self.log_time, self.position[:, column],
                           self.velocity[:, column], self.effort[:, column])


def read_joint_states(path: str | os.PathLike[str], topics: Collection[str] | None = None,
                      allow_incomplete: bool = False) -> dict[str, JointStateSeries]:
    """{topic: JointStateSeries} of the sensor_msgs/JointState topics in a bag.

    path: a bag directory or a single .mcap file. topics: names to read (default: every
    JointState topic). Raises ValueError for a topic that is not a JointState, and
    IncompleteBagError (a ValueError naming the problems) for a bag that is not finalised or
    has damaged parts, unless allow_incomplete: then what is readable is returned.
    """
    with BagReader(Path(path)) as bag:
        joint_topics = [name for name, info in bag.topics.items()
                        if info.type_name == JOINT_STATE_TYPE]
        if topics is not None:
            for name in topics:
                if name not in bag.topics:
                    raise ValueError(f'{path}: no topic {name!r}')
                if bag.topics[name].type_name != JOINT_STATE_TYPE:
                    raise ValueError(f'{name} is a {bag.topics[name].type_name}, not a JointState')
            joint_topics = list(topics)
        rows: dict[str, list[tuple[int, JointStateFields]]] = {name: [] for name in joint_topics}
        undecodable = dict.fromkeys(joint_topics, 0)
        for message in bag.messages(joint_topics):
            try:
                rows[message.topic].append((message.log_time, decode_joint_state(message.data)))
            except CdrError:
                undecodable[message.topic] += 1
        if not allow_incomplete:
            bag.check_complete()
    return {name: _series(name, rows[name], undecodable[name]) for name in joint_topics}


def _series(topic: str, rows: Sequence[tuple[int, JointStateFields]],
            undecodable: int) -> JointStateSeries:
    columns: dict[str, int] = {}
    for _, (_, _, names, *_) in rows:
        for name in names:
            columns.setdefault(name, len(columns))
    shape = (len(rows), len(columns))
    stamps = np.fromiter((stamp for _, (stamp, *_) in rows), dtype=np.int64, count=len(rows))
    log_times = np.fromiter((t for t, _ in rows), dtype=np.int64, count=len(rows))
    all_names = tuple(columns)
    width = len(all_names)
    if all(names == all_names and len(p) == len(v) == len(e) == width
           for _, (_, _, names, p, v, e) in rows):
        # Every message has every joint and every field (the simulator's case): one array
        # per field straight from the decoded tuples.
        fields = [np.array([row[1][3 + k] for row in rows], dtype=np.float64).reshape(shape)
                  for k in range(3)]
    else:
        fields = [np.full(shape, np.nan) for _ in range(3)]
        for row, (_, (_, _, names, *values)) in enumerate(rows):
            indices = [columns[name] for name in names]
            for array, value in zip(fields, values):
                count = min(len(value), len(indices))
                if count:
                    array[row, indices[:count]] = value[:count]
    seconds = np.multiply(stamps, 1e-9, dtype=np.float64)
    return JointStateSeries(topic=topic, joint_names=all_names, t=seconds,
                            log_time=log_times, position=fields[0], velocity=fields[1],
                            effort=fields[2], undecodable=undecodable)
