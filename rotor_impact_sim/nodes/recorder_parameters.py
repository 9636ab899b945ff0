"""The recorder's parameters and what they select: declarations, checks, the topic filter.

No node here: check_configuration turns the raw parameter values into a Configuration (or a
ConfigurationError saying which value and why), and selected() tells whether it records a topic
(see nodes/recorder.py for the rules in words). rclpy's name helpers expand and validate topic
names as the node would.
"""

from dataclasses import dataclass
import math
import re

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidTopicNameException
from rclpy.expand_topic_name import expand_topic_name
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.validate_full_topic_name import validate_full_topic_name
from rotor_impact_sim.bag.bag_writer import default_bag_directory
from rotor_impact_sim.bag.mcap_writer import DEFAULT_CHUNK_SIZE
from rotor_impact_sim.core.command_line import EXIT_USAGE
from rotor_impact_sim.interface import topics
from rotor_impact_sim.nodes.ros_start import rcl_error_text

NODE_NAME = topics.RECORDER_NODE
EXIT_CONFIGURATION = EXIT_USAGE  # a refused configuration is bad input
# The deepest queue rclpy can hand to the middleware (its QoS depth is a C int): a deeper one
# made every subscription fail, and the recorder record nothing while it warned.
MAX_QUEUE_DEPTH = 2 ** 31 - 1

# name -> (default, description); a default of [] declares a string array.
PARAMETERS = {
    'output': ('', 'bag directory to create; it must not exist (default: '
               'rotor_impact_sim[_<namespace>]_YYYY_MM_DD-HH_MM_SS in the working directory, '
               'with _2, _3, ... if that exists)'),
    'topics': ([], 'topics to record (default: all, or for a recorder in a namespace the '
               'topics in that namespace and /diagnostics and /clock); relative names resolve in '
               "the node's namespace"),
    'include': ([], 'regular expressions: record only topics matching one of them'),
    'exclude': ([], 'regular expressions: never record topics matching one of them'),
    'include_hidden': (False, 'also record hidden topics (a name part starting with _)'),
    'compression': ('zstd', 'MCAP chunk compression: none, zstd or lz4'),
    'chunk_size': (DEFAULT_CHUNK_SIZE, '[bytes] uncompressed size at which a chunk is written'),
    'max_bag_size': (0, '[bytes] start a new file when the current one reaches this; 0 = never'),
    'max_bag_duration': (0.0, '[s] start a new file when the current one spans this much '
                         'receive time; 0 = never'),
    'flush_period': (0.5, '[s] how often buffered messages go to disk: at most this much is '
                     'lost on SIGKILL'),
    'discovery_period': (0.5, '[s] how often the graph is polled for new topics and publishers'),
    'queue_depth': (1000, 'subscription queue depth (KEEP_LAST) per topic'),
    'min_free_space': (16 * 1024 * 1024, '[bytes] stop (exit code 1, bag finalised) when the '
                       'disk has less than this left'),
    'duration': (0.0, '[s] of wall-clock time after which the recorder stops by itself; '
                 '0 = until SIGINT/SIGTERM'),
}


class ConfigurationError(ValueError):
    """Invalid parameters; the message says which and why."""


def parameter_declarations() -> list:
    """(name, default, ParameterDescriptor) of every parameter; a default of [] is string[].

    Read-only: read once at start-up, a change accepted later would say what is not in force.
    """
    return [(name, default, ParameterDescriptor(
        description=description, read_only=True,
        type=ParameterType.PARAMETER_STRING_ARRAY if default == [] else 0))
        for name, (default, description) in PARAMETERS.items()]


@dataclass
class Configuration:
    """The recorder's parameters, checked; include and exclude as compiled patterns."""

    output: str
    topics: list
    include: list  # compiled patterns
    exclude: list
    include_hidden: bool
    compression: str
    chunk_size: int
    max_bag_size: int
    max_bag_duration: float
    flush_period: float
    discovery_period: float
    queue_depth: int
    min_free_space: int
    duration: float
    namespace: str = '/'  # the node's; see selected()


def _compile(patterns, name):
    compiled = []
    for pattern in patterns:
        try:
            compiled.append(re.compile(pattern))
        except re.error as error:
            raise ConfigurationError(f'{name}: invalid regular expression {pattern!r}: '
                                     f'{error}') from None
    return compiled


def validated_full_topic_name(name: str) -> str:
    """Return name if it is a valid fully qualified topic name; else InvalidTopicNameException."""
    validate_full_topic_name(name)
    return name


def check_configuration(values: dict, node_name: str = NODE_NAME,
                        namespace: str = '/') -> Configuration:
    """Validate raw parameter values into a Configuration (ConfigurationError: why not)."""
    compression = str(values['compression']).strip().lower()
    if compression not in ('none', 'zstd', 'lz4'):
        raise ConfigurationError(f'compression must be none, zstd or lz4, got '
                                 f'{values["compression"]!r}')
    for name in ('flush_period', 'discovery_period'):
        value = values[name]
        if not (math.isfinite(value) and 0.0 < value <= 60.0):
            raise ConfigurationError(f'{name} must be > 0 s and <= 60 s, got {value!r}')
    for name in ('max_bag_duration', 'duration'):
        if not (math.isfinite(values[name]) and values[name] >= 0.0):
            raise ConfigurationError(f'{name} must be >= 0 s (0 = no limit), got '
                                     f'{values[name]!r}')
    for name, low in (('chunk_size', 1), ('max_bag_size', 0), ('queue_depth', 1),
                      ('min_free_space', 0)):
        if values[name] < low:
            raise ConfigurationError(f'{name} must be >= {low}, got {values[name]!r}')
    if values['queue_depth'] > MAX_QUEUE_DEPTH:
        raise ConfigurationError(f'queue_depth must be <= {MAX_QUEUE_DEPTH}, got '
                                 f'{values["queue_depth"]!r}')
    topics = []
    for topic in values['topics']:
        try:
            # Expansion leaves some invalid names as they are ('/a//b'): a topic that could
            # never appear in the graph, so recording nothing without a word.
            topics.append(validated_full_topic_name(
                expand_topic_name(topic, node_name, namespace)))
        except (ValueError, RuntimeError, InvalidTopicNameException) as error:
            raise ConfigurationError(f'topics: invalid topic name {topic!r}: '
                                     f'{rcl_error_text(error)}') from None
    return Configuration(
        output=values['output'].strip() or str(default_bag_directory(namespace)), topics=topics,
        namespace=namespace,
        include=_compile(values['include'], 'include'),
        exclude=_compile(values['exclude'], 'exclude'),
        include_hidden=bool(values['include_hidden']), compression=compression,
        chunk_size=int(values['chunk_size']), max_bag_size=int(values['max_bag_size']),
        max_bag_duration=float(values['max_bag_duration']),
        flush_period=float(values['flush_period']),
        discovery_period=float(values['discovery_period']),
        queue_depth=int(values['queue_depth']), min_free_space=int(values['min_free_space']),
        duration=float(values['duration']))


def selected(config: Configuration, name: str) -> bool:
    """Tell whether the configuration records the fully qualified topic name.

    Without topics or include patterns, a recorder in a namespace records that namespace's
    topics and the absolute ones a twin there publishes: another twin's topics are its
    recorder's, not this one's.
    """
    if config.topics and name not in config.topics:
        return False
    if (not config.topics and not config.include
            and not topics.is_twin_topic(name, config.namespace)):
        return False
    if not config.topics and not config.include_hidden and topic_or_service_is_hidden(name):
        return False
    if config.include and not any(p.search(name) for p in config.include):
        return False
    return not any(p.search(name) for p in config.exclude)
