"""The commands of the README and of the docs pages are written for the path they run on.

A fenced bash block is for the ROS-installed path if it uses `ros2` or sources a workspace's
install/setup.bash; there only `ros2` (and the build tools) are on PATH, so the package's
programs must be run through `ros2 run rotor_impact_sim ...`. Every other block is for the
pip-only path, where the programs are on PATH.
"""

from pathlib import Path
import re
import shlex
import subprocess

import pytest
from test_packaging import console_script_names

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
PAGES = [README, *sorted((ROOT / 'docs').glob('*.md'))]
PACKAGE = 'rotor_impact_sim'
# What a ROS-installed block may start a command with: the workspace's set-up and build, and
# ros2 itself (sudo apt: another package's installation).
ROS_PATH_TOOLS = {'mkdir', 'cd', 'source', 'rosdep', 'colcon', 'ros2', 'sudo'}


def commands(block):
    """Return the commands of a bash block: continuations joined, comments dropped."""
    text = block.replace('\\\n', ' ')
    found = []
    for line in text.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            found.append(words)
    return found


def blocks(pages=PAGES):
    """Return ('page line N', commands) of every fenced bash block of the pages."""
    found = []
    for page in pages:
        text = page.read_text()
        found += [(f'{page.relative_to(ROOT)} line {text[:match.start()].count(chr(10)) + 1}',
                   commands(match.group(1)))
                  for match in re.finditer(r'^```bash\n(.*?)^```', text, re.S | re.M)]
    return found


def is_ros_installed_path(block_commands):
    return any(words[0] == 'ros2' or words[:2] == ['source', 'install/setup.bash']
               for words in block_commands)


def ros_blocks(pages=PAGES):
    return [(line, block) for line, block in blocks(pages) if is_ros_installed_path(block)]


def test_the_readme_has_blocks_for_both_paths():
    assert ros_blocks([README]) and len(ros_blocks([README])) < len(blocks([README]))


def test_the_docs_pages_have_blocks_for_both_paths():
    """The docs pages' commands are checked too, not only the README's."""
    docs = PAGES[1:]
    assert ros_blocks(docs) and len(ros_blocks(docs)) < len(blocks(docs))


@pytest.mark.parametrize('line, block', ros_blocks())
def test_a_ros_installed_block_runs_the_programs_through_ros2(line, block):
    programs = set(console_script_names())
    for words in block:
        assert words[0] not in programs, (
            f'{line}: {words[0]} is not on PATH after source '
            f'install/setup.bash; write ros2 run {PACKAGE} {words[0]}')
        assert words[0] in ROS_PATH_TOOLS, f'{line}: {shlex.join(words)}'


# What a pip-only block may start a command with besides the package's programs and the
# repository's scripts.
PIP_PATH_TOOLS = {'python', 'source', 'cd', 'mkdir'}


@pytest.mark.parametrize('line, block', [(line, block) for line, block in blocks()
                                         if not is_ros_installed_path(block)])
def test_a_pip_only_block_runs_the_package_programs_or_its_scripts(line, block):
    programs = set(console_script_names())
    for words in block:
        script = ROOT / words[0]
        assert (words[0] in programs | PIP_PATH_TOOLS
                or words[0].startswith('./') and script.is_file()), (
            f'{line}: {words[0]} is neither a program of the package nor a script of it')


def declared_launch_arguments(launch_file):
    return set(re.findall(r"DeclareLaunchArgument\('(\w+)'", launch_file.read_text()))


@pytest.mark.parametrize('line, block', ros_blocks())
def test_ros2_run_and_launch_name_what_the_package_installs(line, block):
    programs = set(console_script_names())
    for words in block:
        if words[:3] == ['ros2', 'run', PACKAGE]:
            assert words[3] in programs, f'{line}: no executable {words[3]}'
        if words[:3] == ['ros2', 'launch', PACKAGE]:
            launch_file = ROOT / 'launch' / words[3]
            assert launch_file.is_file(), f'{line}: no {launch_file}'
            given = {word.split(':=')[0] for word in words[4:] if ':=' in word}
            assert given <= declared_launch_arguments(launch_file), (line, given)


def test_run_twin_records_under_runs_which_git_ignores(tmp_path):
    """./scripts/run_twin.sh, shortened: its bag is in runs/, not shown by git status."""
    done = subprocess.run([str(ROOT / 'scripts' / 'run_twin.sh'), '--duration', '0.5',
                           '--real-time-factor', '0', '--namespace', '/readme_run_twin'],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    bag = re.search(r'^\[twin\] bag: (\S+)', done.stdout, re.M)
    assert bag, done.stdout
    path = Path(bag.group(1))
    try:
        assert path.parent == ROOT / 'runs' and (path / 'metadata.yaml').is_file()
        ignored = subprocess.run(['git', 'check-ignore', '-q', str(path)], cwd=ROOT)
        if ignored.returncode == 128:
            pytest.skip('not a git checkout')
        assert ignored.returncode == 0, f'{path} would show in git status'
    finally:
        subprocess.run(['rm', '-rf', str(path)], check=True)
