"""Static types: mypy over the packages whose every function is annotated.

mypy and the stubs it needs are pinned in setup.py's test extra; its configuration is
setup.cfg's [mypy] section: every function annotated in full, every body checked. rclpy ships
its own annotations (py.typed), numpy and numba theirs; the ROS message packages ship none,
and mypy reads their generated classes anyway (follow_untyped_imports), so a message's class
and field names are checked where a module uses them, though not the types of the fields.
"""

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]

# What mypy checks, relative to the repository root: whole folders, so that a module added
# to one is checked from the start; single modules elsewhere once they are annotated. Modules
# outside these that they import are read for their types, silently.
CHECKED_PATHS = (
    'rotor_impact_sim/core',
    'rotor_impact_sim/bag',
    'rotor_impact_sim/interface',
    'rotor_impact_sim/bench/bag.py',
    'rotor_impact_sim/bench/traffic.py',
    # What the controller node runs, and the node's ROS-free helpers and parameter plumbing.
    'rotor_impact_sim/control',
    'rotor_impact_sim/nodes/controller_commands.py',
    'rotor_impact_sim/nodes/controller_diagnostics.py',
    'rotor_impact_sim/nodes/controller_parameters.py',
    'rotor_impact_sim/nodes/events_spin.py',
)


def run_mypy(*paths):
    """Run mypy from the repository root with setup.cfg's configuration."""
    return subprocess.run([sys.executable, '-m', 'mypy', '--config-file', 'setup.cfg',
                           '--no-color-output', '--no-error-summary', *paths],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.linter
def test_mypy_finds_errors(tmp_path):
    """The check is real: with the project's settings, known mistakes fail with their codes."""
    bad = tmp_path / 'bad.py'
    bad.write_text('from std_msgs.msg import Float64\n\n\n'
                   'def unannotated(x):\n    return x\n\n\n'
                   'def wrong(message: Float64) -> int:\n'
                   '    message.value = 1.0\n    return str(message)\n')
    result = run_mypy(str(bad))
    assert result.returncode == 1, result.stdout + result.stderr
    for code in ('[no-untyped-def]', '[attr-defined]', '[return-value]'):
        assert code in result.stdout, result.stdout


@pytest.mark.linter
def test_mypy_finds_no_errors():
    result = run_mypy(*CHECKED_PATHS)
    assert result.returncode == 0, result.stdout + result.stderr
