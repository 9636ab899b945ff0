"""A topic the recorder records: its channel, subscription, publishers and the messages lost.

Loss is counted from gaps in each publisher's sequence numbers (note_sequence); qos_from_rclpy
turns the QoS a publisher offers into the form rosbag2 stores in the bag.
"""

from dataclasses import dataclass, field
from typing import Optional

from rclpy.qos import QoSProfile

from rotor_impact_sim.bag.qos import duration_from_nanoseconds, QosProfile


def qos_from_rclpy(profile: QoSProfile) -> QosProfile:
    """Convert an rclpy QoSProfile a publisher offers into rosbag2's stored form."""
    return QosProfile(
        history=profile.history.name.lower(), depth=int(profile.depth),
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline=duration_from_nanoseconds(profile.deadline.nanoseconds),
        lifespan=duration_from_nanoseconds(profile.lifespan.nanoseconds),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration=duration_from_nanoseconds(
            profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


@dataclass
class RecordedTopic:
    """A recorded topic: its bag channel, raw subscription, publishers and message counts."""

    name: str
    type_name: str
    msg_type: type
    channel_id: int
    subscription: object
    reliability: str
    durability: str
    publishers: set = field(default_factory=set)  # endpoint GIDs seen
    messages: int = 0
    # Publication sequence number of each publisher's latest message, by endpoint GID.
    last_sequences: dict = field(default_factory=dict)
    lost: int = 0  # messages missing between consecutive sequence numbers

    def note_sequence(self, sequence: int, publisher: Optional[bytes] = None) -> int:
        """Count the messages missing before this one; return how many (0 if unknown).

        publisher: the endpoint GID the message info names. Each publisher's numbers are
        counted apart. Without one (a middleware that does not say) the numbers of several
        publishers would interleave, so gaps are then counted only while the topic has one.
        A number that does not grow is a restarted publisher and starts the count afresh.
        """
        previous = self.last_sequences.get(publisher, 0)
        self.last_sequences[publisher] = sequence
        if not (previous and sequence > previous + 1
                and (publisher is not None or len(self.publishers) == 1)):
            return 0
        self.lost += sequence - previous - 1
        return sequence - previous - 1
