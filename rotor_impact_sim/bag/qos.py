"""QoS profiles as rosbag2 stores them, without ROS.

rosbag2 (since metadata version 9) writes a publisher's QoS with policy names as strings
(`keep_last`, `reliable`, ...) and durations as {sec, nsec}; an infinite duration is
RMW_DURATION_INFINITE = {sec: 9223372036, nsec: 854775807}. The same list of profiles appears
twice: in metadata.yaml as a YAML sequence, and in the MCAP channel's `offered_qos_profiles`
metadata as that sequence dumped to text by yaml-cpp (format_profiles_yaml() reproduces
yaml-cpp's output byte for byte). Older bags (version <= 8) used the rmw enum integers; both
forms are read.
"""

from dataclasses import asdict, dataclass
from typing import Any, Mapping, Sequence

from rotor_impact_sim.core.config import load_yaml
from rotor_impact_sim.core.text import excerpt
import yaml

INFINITE_NANOSECONDS = 2 ** 63 - 1  # RMW_DURATION_INFINITE
INFINITE = divmod(INFINITE_NANOSECONDS, 1_000_000_000)  # (9223372036, 854775807)

# rmw enum values (rmw/types.h), index = integer used by metadata version <= 8.
HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
              'best_available')

FIELDS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
          'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
DURATION_FIELDS = ('deadline', 'lifespan', 'liveliness_lease_duration')


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile; durations are (sec, nsec) pairs."""

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: str = 'automatic'
    liveliness_lease_duration: tuple[int, int] = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> dict[str, Any]:
        """Return the profile as rosbag2 version 9 writes it into metadata.yaml."""
        data = asdict(self)
        for name in DURATION_FIELDS:
            sec, nsec = getattr(self, name)
            data[name] = {'sec': int(sec), 'nsec': int(nsec)}
        return data


def duration_from_nanoseconds(nanoseconds: int) -> tuple[int, int]:
    """Return (sec, nsec) of a duration in ns; >= 2**63 - 1 is RMW_DURATION_INFINITE."""
    if nanoseconds >= INFINITE_NANOSECONDS:
        return INFINITE
    return divmod(int(nanoseconds), 1_000_000_000)


def _policy(value: object, names: Sequence[str], field_name: str) -> str:
    if isinstance(value, bool):
        raise ValueError(f'{field_name}: {excerpt(value)} is not a policy')
    if isinstance(value, int):
        if 0 <= value < len(names):
            return names[value]
        return 'unknown'
    text = value.strip().lower() if isinstance(value, str) else ''
    return text if text in names else 'unknown'


def _duration(value: object) -> tuple[int, int]:
    if isinstance(value, dict):
        return int(value.get('sec', 0)), int(value.get('nsec', 0))
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return int(value[0]), int(value[1])
    raise ValueError(f'duration {excerpt(value)} is not {{sec, nsec}}')


def profile_from_dict(data: Mapping[str, Any]) -> QosProfile:
    """Return the QosProfile of a metadata.yaml / channel metadata mapping (version 8 or 9)."""
    return QosProfile(
        history=_policy(data.get('history', 'unknown'), HISTORY, 'history'),
        depth=int(data.get('depth', 0)),
        reliability=_policy(data.get('reliability', 'unknown'), RELIABILITY, 'reliability'),
        durability=_policy(data.get('durability', 'unknown'), DURABILITY, 'durability'),
        deadline=_duration(data.get('deadline', INFINITE)),
        lifespan=_duration(data.get('lifespan', INFINITE)),
        liveliness=_policy(data.get('liveliness', 'unknown'), LIVELINESS, 'liveliness'),
        liveliness_lease_duration=_duration(data.get('liveliness_lease_duration', INFINITE)),
        avoid_ros_namespace_conventions=bool(data.get('avoid_ros_namespace_conventions',
                                                      False)))


def profiles_from_yaml(value: object) -> list[QosProfile]:
    """Parse [QosProfile] from a YAML sequence, its text (channel metadata), or '' / None.

    Raises ValueError naming the problem, whatever is wrong with the text or its structure.
    """
    if value in (None, '', []):
        return []
    if isinstance(value, str):
        try:
            value = load_yaml(value)
        except yaml.YAMLError as error:
            raise ValueError('offered_qos_profiles is not valid YAML: '
                             + ' '.join(str(error).split())) from None
        if value is None:
            return []
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        raise ValueError('offered_qos_profiles is not a list of mappings')
    try:
        return [profile_from_dict(item) for item in value]
    except (TypeError, OverflowError) as error:  # int() of a list, of .inf
        raise ValueError(f'offered_qos_profiles: {error}') from None


def format_profiles_yaml(profiles: Sequence[QosProfile]) -> str:
    """Format profiles as yaml-cpp's YAML::Dump writes them (rosbag2's channel metadata)."""
    if not profiles:
        return '[]'
    lines = []
    for profile in profiles:
        item = []
        for name in FIELDS:
            value = getattr(profile, name)
            if name in DURATION_FIELDS:
                item.append(f'{name}:')
                item.append(f'  sec: {int(value[0])}')
                item.append(f'  nsec: {int(value[1])}')
            elif isinstance(value, bool):
                item.append(f'{name}: {"true" if value else "false"}')
            else:
                item.append(f'{name}: {value}')
        lines.append('- ' + item[0])
        lines.extend('  ' + line for line in item[1:])
    return '\n'.join(lines)


def subscription_policies(profiles: Sequence[QosProfile]) -> tuple[str, str]:
    """Return the (reliability, durability) to request to hear from all these publishers.

    rosbag2's adapt_request_to_offers: reliable only if every publisher offers reliable,
    transient_local only if every publisher offers it; otherwise the always-compatible
    best_effort / volatile.
    """
    if not profiles:
        return 'reliable', 'volatile'
    reliable = all(p.reliability == 'reliable' for p in profiles)
    transient_local = all(p.durability == 'transient_local' for p in profiles)
    return ('reliable' if reliable else 'best_effort',
            'transient_local' if transient_local else 'volatile')


def publisher_policies(profiles: Sequence[QosProfile]) -> tuple[str, str, int]:
    """Return (reliability, durability, depth) to re-publish a topic recorded with these."""
    reliability, durability = subscription_policies(profiles)
    depths = [p.depth for p in profiles if p.history == 'keep_last' and p.depth > 0]
    return reliability, durability, max(depths) if depths else 0
