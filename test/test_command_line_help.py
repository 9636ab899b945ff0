"""Every command line of the package prints its --help (argparse formats help lazily)."""

import argparse

import pytest
from rotor_impact_sim.bag import repair
from rotor_impact_sim.bench import core as benchmark, latency
from rotor_impact_sim.nodes import replay as replay_node
from rotor_impact_sim.studies import calibration_study, cli as analysis_cli
from rotor_impact_sim.tools import foxglove_layout, twin


def analyze_commands():
    """Return the subcommands of `analyze`, as its parser lists them."""
    parser = analysis_cli.build_parser()
    subcommands = next(action for action in parser._actions
                       if isinstance(action, argparse._SubParsersAction))
    return sorted(subcommands.choices)


def help_text(main, argv, capsys):
    with pytest.raises(SystemExit) as ended:
        main(argv)
    assert ended.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize('command', analyze_commands())
def test_every_analyze_subcommand_prints_its_help(command, capsys):
    text = help_text(analysis_cli.main, [command, '--help'], capsys)
    assert text.startswith(f'usage: analyze {command}')


def replay_main(argv):
    """Run replay's main, which takes the whole command line, program name first."""
    return replay_node.main(['replay'] + argv)


@pytest.mark.parametrize('main, program', [
    (twin.main, 'rotor-impact-twin'), (benchmark.main, 'rotor-impact-bench'),
    (repair.main, 'rotor-impact-bag-repair'), (replay_main, 'replay'),
    (foxglove_layout.main, 'rotor-impact-foxglove-layout'),
    (calibration_study.main, ''), (latency.main, '')])
def test_every_command_line_prints_its_help(main, program, capsys):
    text = help_text(main, ['--help'], capsys)
    assert text.startswith('usage: ' + program)
