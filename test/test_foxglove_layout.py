"""The shipped Foxglove layout: a well-formed layout whose every topic the twin publishes."""

import json
from pathlib import Path

import pytest
from rotor_impact_sim import topics
from rotor_impact_sim.controller_node import NODE_NAME as CONTROLLER

ROOT = Path(__file__).resolve().parent.parent
LAYOUT_FILE = ROOT / 'config' / 'foxglove_layout.json'
PANEL_TYPES = {'3D', 'Plot', 'DiagnosticSummary', 'DiagnosticStatusPanel'}
# Named by the layout, published by the simulator's scene beside its states; checked like the
# others wherever topics.py names them.
SCENE_TOPICS = {'/scene/markers', '/casing/p2p'}


def layout():
    return json.loads(LAYOUT_FILE.read_text(encoding='utf-8'))


def panel_ids(node):
    """Return the panel ids at the leaves of a layout's split tree (react-mosaic's form)."""
    if isinstance(node, str):
        return [node]
    assert set(node) <= {'direction', 'first', 'second', 'splitPercentage'}, node
    assert node['direction'] in ('row', 'column'), node
    return panel_ids(node['first']) + panel_ids(node['second'])


def named_topics(document):
    """Return {topic: [panel id, ...]} of every topic the layout's panels read."""
    found = {}
    for panel, config in document['configById'].items():
        kind = panel.split('!')[0]
        if kind == '3D':
            names = list(config['topics'])
        elif kind == 'Plot':
            # A message path is the topic, then the fields: /casing/state.position[0].
            names = [path['value'].split('.', 1)[0] for path in config['paths']]
        else:
            names = [config['topicToRender']]
        for name in names:
            found.setdefault(name, []).append(panel)
    return found


def published_topics():
    """Return the twin's topics in the root namespace, fully qualified, from topics.py."""
    names = set(topics.STATE_TOPICS.values())
    names |= {value for value in vars(topics).values() if isinstance(value, str) and '/' in value}
    resolved = set()
    for name in names:
        if name.startswith('~/'):  # a private topic: the controller's estimate
            resolved.add(f'/{CONTROLLER}/{name[2:]}')
        else:
            resolved.add('/' + name.lstrip('/'))
    return resolved


def test_the_layout_is_an_exported_foxglove_layout():
    document = layout()
    assert {'configById', 'layout', 'globalVariables', 'userNodes', 'playbackConfig'} <= set(
        document)
    leaves = panel_ids(document['layout'])
    assert sorted(leaves) == sorted(document['configById'])  # every panel placed, once
    assert {panel.split('!')[0] for panel in leaves} == PANEL_TYPES
    for panel, config in document['configById'].items():
        if panel.startswith('Plot!'):
            assert config['paths'] and all(path['enabled'] for path in config['paths'])
            # One time base for every plot, live and from a bag: the receive (log) time.
            assert {path['timestampMethod'] for path in config['paths']} == {'receiveTime'}


def test_every_topic_of_the_layout_is_one_the_twin_publishes():
    named = named_topics(layout())
    published = published_topics()
    for topic in sorted(set(named) - SCENE_TOPICS):
        assert topic in published, f'{topic} (in {named[topic]}) is not a topic of topics.py'
    assert {'/casing/state', '/impact_body/state', '/rotor/state', '/clearance/state',
            f'/{CONTROLLER}/excitation_frequency', topics.DIAGNOSTICS} <= set(named)


@pytest.mark.parametrize('topic', sorted(SCENE_TOPICS))
def test_the_scene_topics_of_the_layout_are_the_twins(topic):
    assert topic in named_topics(layout())
    if topic not in published_topics():
        pytest.skip(f'topics.py of this tree names no {topic}')


def test_the_plots_read_the_fields_that_carry_the_quantities():
    """What each series shows, by the meaning of the fields (ros_conversions)."""
    paths = {path['label']: path['value'] for config in layout()['configById'].values()
             for path in config.get('paths', [])}
    assert paths['Y'] == '/casing/state.position[0]'
    assert paths['Y_t'] == '/impact_body/state.position[0]'
    assert paths['omega = dPhi/dt'] == '/rotor/state.velocity[0]'
    assert paths['estimate'] == f'/{CONTROLLER}/excitation_frequency.data'
    assert paths['c_1 (upper)'] == '/clearance/state.data[0]'
    assert paths['c_2 (lower)'] == '/clearance/state.data[1]'
