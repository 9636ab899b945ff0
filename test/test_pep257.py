"""Docstring style: pydocstyle with the settings in setup.cfg's [pydocstyle] section.

ament_pep257 itself is not on the package registry; setup.cfg says how these settings relate to
it (the pep257 convention, missing docstrings allowed as in ament).
"""

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]


def python_paths():
    """Return the files and directories to check: all of the project's Python code."""
    paths = [p for p in ('rotor_impact_sim', 'test', 'launch', 'scripts') if (ROOT / p).is_dir()]
    paths += sorted(p.name for p in ROOT.glob('*.py'))
    return paths


def run_pydocstyle(*args, cwd=ROOT):
    """Run pydocstyle (it reads setup.cfg from the checked files' directories upwards)."""
    return subprocess.run([sys.executable, '-m', 'pydocstyle', *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.linter
def test_pep257_finds_a_violation(tmp_path):
    """The check is real: with the project's settings, known violations fail with their codes."""
    (tmp_path / 'setup.cfg').write_text((ROOT / 'setup.cfg').read_text())
    bad = tmp_path / 'test_bad.py'  # a test file name: test files are checked too
    bad.write_text("'''No period'''\n\n\ndef f():\n    \"\"\"Returns a thing.\"\"\"\n")
    result = run_pydocstyle(bad.name, cwd=tmp_path)
    assert result.returncode == 1, result.stdout + result.stderr
    for code in ('D300', 'D400', 'D401'):
        assert code in result.stdout, result.stdout


@pytest.mark.linter
def test_pep257():
    result = run_pydocstyle(*python_paths())
    assert result.returncode == 0, (
        f'pydocstyle found docstring style errors:\n{result.stdout}{result.stderr}')
