"""Code style: flake8 with ament_flake8's settings and plugins over the package's Python files.

ament_flake8 itself is not on the package registry, so this runs plain flake8 with the
configuration ament_flake8 ships (copied into setup.cfg's [flake8] section) and the plugins
ament_flake8 depends on, which must be installed: without them flake8 would silently skip
their checks.
"""

from importlib import metadata
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]

# ament_flake8's plugins (its package.xml), by distribution name; flake8-docstrings is left to
# test_pep257.py.
REQUIRED_PLUGINS = ('flake8-blind-except', 'flake8-builtins', 'flake8-class-newline',
                    'flake8-comprehensions', 'flake8-deprecated', 'flake8-import-order',
                    'flake8-quotes')


def python_paths():
    """Return the files and directories to check: all of the project's Python code."""
    paths = [p for p in ('rotor_impact_sim', 'test', 'launch', 'scripts') if (ROOT / p).is_dir()]
    paths += sorted(p.name for p in ROOT.glob('*.py'))
    return paths


def run_flake8(*args):
    """Run flake8 from the repository root (so setup.cfg applies); return the completed process."""
    return subprocess.run([sys.executable, '-m', 'flake8', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def installed_flake8_plugins():
    """Return the normalised names of the distributions that register flake8 checks."""
    return {dist.metadata['Name'].lower().replace('_', '-')
            for dist in metadata.distributions()
            if any(ep.group == 'flake8.extension' for ep in dist.entry_points)}


@pytest.mark.linter
def test_flake8_plugins_installed():
    missing = sorted(set(REQUIRED_PLUGINS) - installed_flake8_plugins())
    assert not missing, (f'flake8 plugins missing: {missing}; they are in the test extra '
                         "(pip install '.[test]'; scripts/run_tests.sh installs it)")


@pytest.mark.linter
def test_flake8_finds_a_violation(tmp_path):
    """The check is real: a file with known violations fails with their codes."""
    bad = tmp_path / 'bad.py'
    bad.write_text('import os, sys\nx = "double quotes"\nlist = [i for i in range(3)]\n'
                   + 'y = 1  # ' + 'z' * 100 + '\n')
    result = run_flake8(str(bad))
    assert result.returncode == 1
    for code in ('E401', 'F401', 'Q000', 'A001', 'E501'):
        assert code in result.stdout, result.stdout


@pytest.mark.linter
def test_flake8():
    result = run_flake8(*python_paths())
    assert result.returncode == 0, (
        f'flake8 found code style errors / warnings:\n{result.stdout}{result.stderr}')
