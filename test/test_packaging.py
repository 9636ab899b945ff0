"""Packaging: both install paths, built for real, and package.xml against what the code imports.

1. The ROS way: `colcon build` of a clean copy of the sources in a temporary workspace, then the
   exact lookup `ros2 run rotor_impact_sim simulator` does (ros2cli is not on the registry, so its
   logic is repeated here): the ament index gives the package prefix, the executable is the one
   file named `simulator` under <prefix>/lib/rotor_impact_sim, and it starts the node.
2. The pip-only way: a wheel installed into a fresh virtual environment together with
   requirements-ros.txt puts the console scripts on PATH and the data files under the prefix.
3. package.xml is valid for catkin_pkg (else colcon silently treats the package as plain Python)
   and declares every module the code imports; setup.py and requirements-ros.txt agree with it.

The builds are module-scoped and shared by the tests that inspect them.
"""

import ast
import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace
import zipfile

import pytest

pytestmark = pytest.mark.packaging

ROOT = Path(__file__).resolve().parents[1]
PKG = 'rotor_impact_sim'
RUN_ARGS = ['--ros-args', '-p', 'duration:=0.2', '-p', 'real_time_factor:=0.0']
SHARE_FILES = ('package.xml', 'config/params.yaml', 'config/foxglove_layout.json',
               'launch/twin.launch.py')

# Top-level entries of the repository that are not part of a source checkout.
NOT_SOURCE = {'.git', '.venv', 'build', 'install', 'log', 'results', '.pytest_cache'}


# --------------------------------------------------------------------------------------------
# helpers

def stage_source(dest):
    """Copy the package's sources to dest as a fresh clone would have them (no build products)."""
    def ignore(directory, names):
        ignored = {n for n in names
                   if n in ('__pycache__',) or n.endswith(('.egg-info', '.pyc', '.nbi', '.nbc'))}
        if Path(directory) == ROOT:
            ignored |= NOT_SOURCE & set(names)
        return ignored
    shutil.copytree(ROOT, dest, ignore=ignore, symlinks=True)
    return dest


def tool(name):
    """Return the path of a command-line tool of this Python environment (colcon, ...)."""
    candidate = Path(sys.executable).parent / name
    found = str(candidate) if candidate.exists() else shutil.which(name)
    if not found:
        pytest.fail(f'{name} is not installed in this environment; it is in the test extra '
                    '(scripts/run_tests.sh sets everything up)')
    return found


def underlay_env():
    """Return the environment with the ROS installation (the underlay) on AMENT_PREFIX_PATH.

    In the pip-only venv the venv prefix is that underlay (rclpy, the message packages); on a
    ROS machine it is whatever setup.bash was sourced before the tests.
    """
    env = dict(os.environ)
    if not env.get('AMENT_PREFIX_PATH') and (Path(sys.prefix) / 'share/ament_index').is_dir():
        env['AMENT_PREFIX_PATH'] = sys.prefix
    for var in ('COLCON_PREFIX_PATH', 'COLCON_CURRENT_PREFIX'):
        env.pop(var, None)
    return env


def run(cmd, timeout=300, **kwargs):
    """Run a command, capture its output, return the completed process."""
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kwargs)


def describe(result):
    """Return a command's exit code and output, for an assertion message."""
    return (f'exit code {result.returncode}\n--- stdout\n{result.stdout[-6000:]}'
            f'\n--- stderr\n{result.stderr[-6000:]}')


def get_executable_paths(prefix, package_name):
    """Return the executables of a package under its prefix, as ros2pkg's api finds them."""
    base_path = os.path.join(prefix, 'lib', package_name)
    executable_paths = []
    for dirpath, dirnames, filenames in os.walk(base_path):
        dirnames[:] = sorted(d for d in dirnames if d[0] not in ['.'])
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                executable_paths.append(path)
    return executable_paths


def read_setup_py():
    """Return the literal keyword arguments of setup() in setup.py (name, version, ...)."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    constants = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            try:
                constants[node.targets[0].id] = ast.literal_eval(node.value)
            except (ValueError, AttributeError):
                pass
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', None) == 'setup')
    kwargs = {}
    for keyword in call.keywords:
        if isinstance(keyword.value, ast.Name) and keyword.value.id in constants:
            kwargs[keyword.arg] = constants[keyword.value.id]
            continue
        try:
            kwargs[keyword.arg] = ast.literal_eval(keyword.value)
        except ValueError:
            pass
    return kwargs


def requirement_name(requirement):
    """Return the normalised project name of a requirement string ('PyYAML>=6' -> 'pyyaml')."""
    return re.split(r'[\s<>=!~;\[]', requirement.strip(), maxsplit=1)[0].lower().replace('_', '-')


def console_script_names():
    """Return the names of the console scripts setup.py declares."""
    scripts = read_setup_py()['entry_points']['console_scripts']
    return sorted(entry.split('=')[0].strip() for entry in scripts)


# --------------------------------------------------------------------------------------------
# the ROS way: colcon build, then the ros2 run contract

@pytest.fixture(scope='module')
def colcon_ws():
    """Build a clean copy of the package with colcon in a temporary workspace."""
    ws = Path(tempfile.mkdtemp(prefix='rotor_colcon_ws.'))
    try:
        stage_source(ws / 'src' / PKG)
        colcon = tool('colcon')
        env = underlay_env()
        common = [colcon, '--log-base', str(ws / 'log')]
        listed = run(common + ['list', '--base-paths', 'src'], cwd=ws, env=env)
        built = run(common + ['build', '--base-paths', 'src', '--build-base', str(ws / 'build'),
                              '--install-base', str(ws / 'install'),
                              '--event-handlers', 'console_direct+'],
                    cwd=ws, env=env)
        if built.returncode != 0:
            pytest.fail(f'colcon build failed:\n{describe(built)}')
        yield SimpleNamespace(ws=ws, install=ws / 'install', prefix=ws / 'install' / PKG,
                              listed=listed, env=env)
    finally:
        shutil.rmtree(ws, ignore_errors=True)


def in_sourced_workspace(ws, script, env, timeout=120, **kwargs):
    """Run a bash script after `source install/setup.bash`, as a ROS user's shell would."""
    # setup.bash is not written for `set -u`; `set -e` stops at a failing source.
    wrapped = f'set -e\nsource "{ws.install}/setup.bash"\n{script}'
    return run(['bash', '-c', wrapped], timeout=timeout, env=env, cwd=ws.ws, **kwargs)


LOOKUP = r"""
import json, os, sys
from ament_index_python.packages import get_package_prefix, get_package_share_directory
import rotor_impact_sim
print(json.dumps({
    'prefix': get_package_prefix('rotor_impact_sim'),
    'share': get_package_share_directory('rotor_impact_sim'),
    'module': rotor_impact_sim.__file__,
    'ament_prefix_path': os.environ.get('AMENT_PREFIX_PATH', ''),
}))
"""


@pytest.fixture(scope='module')
def ros_lookup(colcon_ws):
    """Ask the ament index about the package, in the sourced workspace."""
    env = dict(colcon_ws.env, PY=sys.executable, LOOKUP=LOOKUP)
    result = in_sourced_workspace(colcon_ws, '"$PY" -c "$LOOKUP"', env)
    assert result.returncode == 0, describe(result)
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_colcon_recognises_ament_python(colcon_ws):
    """catkin_pkg accepted package.xml: colcon types the package ros.ament_python."""
    assert colcon_ws.listed.returncode == 0, describe(colcon_ws.listed)
    rows = [line.split('\t') for line in colcon_ws.listed.stdout.splitlines()]
    assert [PKG, f'src/{PKG}', '(ros.ament_python)'] in rows, colcon_ws.listed.stdout


def test_setup_bash_puts_the_prefix_on_ament_prefix_path(colcon_ws, ros_lookup):
    paths = ros_lookup['ament_prefix_path'].split(os.pathsep)
    assert paths[0] == str(colcon_ws.prefix), paths


def test_ament_index_finds_the_built_package(colcon_ws, ros_lookup):
    assert ros_lookup['prefix'] == str(colcon_ws.prefix)
    assert ros_lookup['share'] == str(colcon_ws.prefix / 'share' / PKG)
    # The Python package imported is the built one, not another install of it.
    assert Path(ros_lookup['module']).is_relative_to(colcon_ws.prefix), ros_lookup['module']


def test_ros2_run_finds_exactly_one_simulator_executable(colcon_ws, ros_lookup):
    paths = get_executable_paths(ros_lookup['prefix'], PKG)
    matches = [p for p in paths if os.path.basename(p) == 'simulator']
    assert matches == [str(colcon_ws.prefix / 'lib' / PKG / 'simulator')], paths
    assert os.path.isfile(matches[0]) and os.access(matches[0], os.X_OK)
    # Every console script is a ros2 run executable (setup.cfg's install_scripts).
    assert sorted(map(os.path.basename, paths)) == console_script_names()


@pytest.mark.parametrize('relative', SHARE_FILES)
def test_share_directory_holds(colcon_ws, ros_lookup, relative):
    installed = Path(ros_lookup['share']) / relative
    assert installed.is_file(), f'{installed} missing; is it in setup.py data_files?'
    assert installed.read_bytes() == (ROOT / relative).read_bytes()


def test_ament_resource_marker_installed(colcon_ws):
    assert (colcon_ws.prefix / 'share/ament_index/resource_index/packages' / PKG).is_file()


def test_ros2_run_simulator_runs_and_exits_0(colcon_ws, ros_lookup):
    """`ros2 run rotor_impact_sim simulator --ros-args -p duration:=0.2 ...` (rtf 0) exits 0."""
    exe = str(colcon_ws.prefix / 'lib' / PKG / 'simulator')
    env = dict(colcon_ws.env, EXE=exe)
    args = ' '.join(RUN_ARGS)
    result = in_sourced_workspace(colcon_ws, f'exec "$EXE" {args}', env, timeout=180)
    assert result.returncode == 0, describe(result)
    assert 'Traceback' not in result.stderr, describe(result)


PROBE = r"""
import sys, time
import rclpy
rclpy.init()
node = rclpy.create_node('packaging_probe')
deadline = time.monotonic() + float(sys.argv[2])
while time.monotonic() < deadline:
    if sys.argv[1] in node.get_node_names():
        print('seen')
        break
    rclpy.spin_once(node, timeout_sec=0.1)
else:
    print('not seen:', node.get_node_names())
node.destroy_node()
rclpy.shutdown()
"""


def test_ros2_run_simulator_starts_a_node(colcon_ws):
    """The executable starts a real ROS 2 node (seen in the graph), and Ctrl-C ends it with 0."""
    name = f'packaging_check_{os.getpid()}'
    exe = str(colcon_ws.prefix / 'lib' / PKG / 'simulator')
    env = dict(colcon_ws.env, EXE=exe)
    with tempfile.TemporaryFile('w+') as out, tempfile.TemporaryFile('w+') as probe_out:
        node = subprocess.Popen(
            ['bash', '-c', f'source "{colcon_ws.install}/setup.bash" && exec "$EXE" --ros-args '
             f'-r __node:={name} -p duration:=0.0 -p real_time_factor:=1.0'],
            env=env, stdout=out, stderr=subprocess.STDOUT, cwd=colcon_ws.ws)
        # The probe prints the line 'seen'; Fast DDS may add (harmless) transport errors to the
        # output, e.g. when a shared-memory port file is held by another process.
        probe = subprocess.Popen([sys.executable, '-c', PROBE, name, '60'], env=colcon_ws.env,
                                 stdout=probe_out, stderr=subprocess.STDOUT)
        try:
            while probe.poll() is None and node.poll() is None:
                time.sleep(0.1)
            exited_early = node.poll() is not None
            if not exited_early:
                probe.wait(timeout=90)
                node.send_signal(signal.SIGINT)
                node.wait(timeout=30)
        finally:
            for process in (probe, node):
                if process.poll() is None:
                    process.kill()
                    process.wait()
        out.seek(0)
        probe_out.seek(0)
        log, seen = out.read()[-6000:], probe_out.read()
    assert not exited_early, (f'with duration 0 the simulator must run until stopped; it exited '
                              f'with {node.returncode}:\n{log}')
    assert 'seen' in seen.splitlines(), f'probe: {seen}\n--- simulator\n{log}'
    assert node.returncode == 0, f'exit code {node.returncode} after SIGINT\n{log}'


# --------------------------------------------------------------------------------------------
# the pip-only way: a wheel into a fresh virtual environment

@pytest.fixture(scope='module')
def pip_venv():
    """Build a wheel from a clean copy and install it with requirements-ros.txt in a new venv."""
    if sys.version_info[:2] != (3, 11):
        pytest.skip('the pip-only path needs CPython 3.11: the ROS 2 Kilted wheels are cp311')
    tmp = Path(tempfile.mkdtemp(prefix='rotor_pip_venv.'))
    try:
        src = stage_source(tmp / 'src')
        built = run([sys.executable, '-m', 'pip', 'wheel', '--no-deps', '--no-input',
                     '--disable-pip-version-check', '-w', str(tmp / 'dist'), str(src)])
        assert built.returncode == 0, describe(built)
        wheel = next((tmp / 'dist').glob('rotor_impact_sim-*.whl'))
        venv = tmp / 'venv'
        made = run([sys.executable, '-m', 'venv', str(venv)])
        assert made.returncode == 0, describe(made)
        python = venv / 'bin' / 'python'
        env = {k: v for k, v in os.environ.items()
               if k not in ('VIRTUAL_ENV', 'PYTHONPATH', 'AMENT_PREFIX_PATH', 'PYTHONHOME')}
        # --no-compile: byte-compiling all of scipy, matplotlib, dask, ... would be most of the
        # time spent; what runs is compiled on import anyway.
        installed = run([str(python), '-m', 'pip', 'install', '--no-input', '--no-compile',
                         '--disable-pip-version-check', '-r', str(ROOT / 'requirements-ros.txt'),
                         str(wheel)], env=env, timeout=600)
        assert installed.returncode == 0, describe(installed)
        env.update(VIRTUAL_ENV=str(venv), PATH=f'{venv / "bin"}{os.pathsep}{env["PATH"]}',
                   AMENT_PREFIX_PATH=str(venv))
        yield SimpleNamespace(venv=venv, wheel=wheel, env=env, python=python)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def test_wheel_does_not_pull_ros(pip_venv):
    """On a ROS machine rclpy comes from ROS: the package's own requirements name no ROS wheel."""
    with zipfile.ZipFile(pip_venv.wheel) as wheel:
        meta = next(n for n in wheel.namelist() if n.endswith('.dist-info/METADATA'))
        requires = [line.split(':', 1)[1].strip()
                    for line in wheel.read(meta).decode().splitlines()
                    if line.startswith('Requires-Dist:')]
    runtime = [r for r in requires if 'extra ==' not in r]
    assert runtime, requires
    assert not [r for r in requires if requirement_name(r).startswith('ros-')
                or requirement_name(r) == 'rclpy'], requires


def test_pip_console_scripts_on_path(pip_venv):
    for name in console_script_names():
        found = shutil.which(name, path=pip_venv.env['PATH'])
        assert found == str(pip_venv.venv / 'bin' / name), (name, found)


@pytest.mark.parametrize('relative', SHARE_FILES)
def test_pip_data_files_in_prefix(pip_venv, relative):
    installed = pip_venv.venv / 'share' / PKG / relative
    assert installed.is_file(), f'{installed} missing; is it in setup.py data_files?'
    assert installed.read_bytes() == (ROOT / relative).read_bytes()


def test_pip_prefix_is_an_ament_prefix(pip_venv):
    code = ('from ament_index_python.packages import get_package_share_directory as s; '
            f'print(s("{PKG}"))')
    result = run([str(pip_venv.python), '-c', code], env=pip_venv.env, timeout=120)
    assert result.returncode == 0, describe(result)
    assert result.stdout.strip().splitlines()[-1] == str(pip_venv.venv / 'share' / PKG)


def test_pip_simulator_runs_and_exits_0(pip_venv):
    start = time.monotonic()
    result = run(['simulator', *RUN_ARGS], env=pip_venv.env, timeout=180)
    assert result.returncode == 0, describe(result)
    assert 'Traceback' not in result.stderr, describe(result)
    assert time.monotonic() - start < 180


# --------------------------------------------------------------------------------------------
# package.xml, setup.py and requirements-ros.txt against each other and the code

# Module -> (rosdep key, PyPI project) for the non-ROS Python packages the project uses.
PYTHON_DEPS = {
    'numpy': ('python3-numpy', 'numpy'),
    'scipy': ('python3-scipy', 'scipy'),
    'numba': ('python3-numba', 'numba'),
    'yaml': ('python3-yaml', 'pyyaml'),
    'pytest': ('python3-pytest', 'pytest'),
    'hypothesis': ('python3-hypothesis', 'hypothesis'),
    'catkin_pkg': ('python3-catkin-pkg', 'catkin-pkg'),
    'flake8': ('python3-flake8', 'flake8'),
    'pydocstyle': ('python3-pydocstyle', 'pydocstyle'),
    'matplotlib': ('python3-matplotlib', 'matplotlib'),
    'psutil': ('python3-psutil', 'psutil'),
    'dask': ('python3-dask', 'dask'),
    'distributed': ('python3-distributed', 'distributed'),
    'zstandard': ('python3-zstandard', 'zstandard'),
    'lz4': ('python3-lz4', 'lz4'),
    'mcap': ('mcap', 'mcap'),
    'mcap_ros2': ('mcap-ros2-support', 'mcap-ros2-support'),
    'rosbags': ('rosbags', 'rosbags'),
    'foxglove': ('foxglove-sdk', 'foxglove-sdk'),
    'websockets': ('python3-websockets', 'websockets'),
}
# ROS packages whose Python module has the package's name, besides *_msgs / *_srvs / ...
ROS_PACKAGES = {'rclpy', 'launch', 'launch_ros', 'ament_index_python', 'rosidl_runtime_py',
                'rosbag2_py', 'message_filters', 'tf2_ros'}
ROS_INTERFACE_PACKAGE = re.compile(r'.+_(msgs|srvs|actions|interfaces)$')
# ROS packages the Python registry has no wheels of: nothing for requirements-ros.txt.
NOT_ON_REGISTRY = {'launch', 'launch_ros', 'ros2launch', 'rosidl_runtime_py', 'rosbag2_py'}
# Dependencies with neither a rosdep key nor a ROS wheel: pip installs them from setup.py.
PIP_ONLY = {'foxglove-sdk'}
# What the package promises to depend on, whatever the code imports today.
REQUIRED_EXEC_DEPENDS = {'rclpy', 'std_msgs', 'sensor_msgs', 'std_srvs', 'diagnostic_msgs',
                         'rosgraph_msgs', 'visualization_msgs', 'builtin_interfaces',
                         'rcl_interfaces',
                         'python3-numpy', 'python3-scipy', 'python3-numba', 'python3-yaml'}


@pytest.fixture(scope='module')
def package():
    """package.xml as catkin_pkg parses it."""
    from catkin_pkg.package import parse_package
    return parse_package(str(ROOT / 'package.xml'))


def imported_modules(paths):
    """Return {top-level module: [file, ...]} for the absolute imports in the given files."""
    found = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split('.')[0], []).append(str(path.relative_to(ROOT)))
    return found


def dependency_keys(modules, local):
    """Map imported modules to rosdep keys; return (keys, unknown modules)."""
    keys, unknown = {}, []
    for module, files in sorted(modules.items()):
        if module in sys.stdlib_module_names or module in local or module == '__future__':
            continue
        if module in PYTHON_DEPS:
            keys[PYTHON_DEPS[module][0]] = files
        elif module in ROS_PACKAGES or ROS_INTERFACE_PACKAGE.match(module):
            keys[module] = files
        else:
            unknown.append(f'{module} (in {", ".join(sorted(set(files)))})')
    return keys, unknown


def runtime_sources():
    """Return the Python files installed and run: the package and the launch files."""
    return sorted((ROOT / PKG).rglob('*.py')) + sorted((ROOT / 'launch').glob('*.py'))


def sources_of_tests():
    """Return the Python files under test/."""
    return sorted((ROOT / 'test').rglob('*.py'))


def test_package_xml_is_valid_for_catkin_pkg(package):
    package.validate()  # raises InvalidPackage, e.g. for a maintainer e-mail it rejects
    setup = read_setup_py()
    assert package.package_format == 3
    assert package.name == setup['name'] == PKG
    assert package.version == setup['version']
    assert [e.content for e in package.exports if e.tagname == 'build_type'] == ['ament_python']
    assert (ROOT / 'resource' / PKG).is_file()


def test_catkin_pkg_would_reject_a_fake_maintainer_email():
    """Negative control: catkin_pkg rejects a fake maintainer e-mail (colcon then ignores us)."""
    from catkin_pkg.package import InvalidPackage, parse_package_string
    text = re.sub(r'email="[^"]*"', 'email="a@b.c"', (ROOT / 'package.xml').read_text())
    with pytest.raises(InvalidPackage):
        parse_package_string(text).validate()


def test_required_exec_depends_declared(package):
    declared = {d.name for d in package.exec_depends}
    assert REQUIRED_EXEC_DEPENDS <= declared, sorted(REQUIRED_EXEC_DEPENDS - declared)


def test_dependency_mapping_sorts_imports():
    """Negative control for the cross-checks below: stdlib and local skipped, others mapped."""
    keys, unknown = dependency_keys({'os': ['a'], 'numpy': ['a'], 'foo_msgs': ['b'],
                                     'helper': ['c'], 'mystery': ['d']}, local={'helper'})
    assert set(keys) == {'python3-numpy', 'foo_msgs'}
    assert unknown == ['mystery (in d)']


def optional_python_projects():
    """Return the PyPI projects of setup.py's optional extras (all but 'test')."""
    extras = read_setup_py()['extras_require']
    return {requirement_name(r) for name, reqs in extras.items() if name != 'test' for r in reqs}


def test_every_runtime_import_is_an_exec_depend(package):
    """Each import is an exec_depend; an optional extra's only needs to be declared at all."""
    keys, unknown = dependency_keys(imported_modules(runtime_sources()), local={PKG})
    assert not unknown, (f'imports of unknown packages: {unknown}; add an exec_depend to '
                         'package.xml and the module to PYTHON_DEPS / ROS_PACKAGES here')
    declared = {d.name for d in package.exec_depends}
    declared_any = declared | {d.name for d in package.test_depends}
    optional_keys = {key for key, project in PYTHON_DEPS.values()
                     if project in optional_python_projects()}
    missing = {key: files for key, files in keys.items()
               if key not in declared and not (key in optional_keys and key in declared_any)}
    assert not missing, f'exec_depend missing in package.xml: {missing}'


def test_every_test_import_is_a_dependency(package):
    local = {PKG, 'test', 'conftest'} | {p.stem for p in sources_of_tests()}
    keys, unknown = dependency_keys(imported_modules(sources_of_tests()), local=local)
    assert not unknown, (f'imports of unknown packages in tests: {unknown}; add a test_depend '
                         'to package.xml and the module to PYTHON_DEPS / ROS_PACKAGES here')
    declared = {d.name for d in package.exec_depends + package.test_depends}
    missing = {key: files for key, files in keys.items() if key not in declared}
    assert not missing, f'test_depend missing in package.xml: {missing}'


def test_setup_py_requires_the_python_dependencies():
    setup = read_setup_py()
    runtime = {requirement_name(r) for r in setup['install_requires']}
    testing = runtime | {requirement_name(r) for r in setup['extras_require']['test']}
    for files, wanted, label in ((runtime_sources(), runtime | optional_python_projects(),
                                  'install_requires or an optional extra'),
                                 (sources_of_tests(), testing, "extras_require['test']")):
        modules = imported_modules(files)
        missing = sorted(PYTHON_DEPS[m][1] for m in modules
                         if m in PYTHON_DEPS and PYTHON_DEPS[m][1] not in wanted)
        assert not missing, f'setup.py {label} lacks {missing}'
    assert not [r for r in runtime if r.startswith('ros-') or r == 'rclpy'], (
        'setup.py must not pull ROS wheels (a ROS machine has its own); they belong in '
        'requirements-ros.txt')


def test_requirements_ros_covers_the_ros_exec_depends(package):
    wheels = {requirement_name(line) for line in
              (ROOT / 'requirements-ros.txt').read_text().splitlines()
              if line.strip() and not line.lstrip().startswith('#')}
    missing = []
    for dep in package.exec_depends:
        name = dep.name
        if name.startswith('python3-') or name in NOT_ON_REGISTRY | PIP_ONLY:
            continue
        wheel = name.replace('_', '-')
        if not {f'ros-kilted-{wheel}', f'ros-{wheel}'} & wheels:
            missing.append(name)
    assert not missing, f'requirements-ros.txt has no wheel for exec_depends {missing}'
    assert 'ros-kilted-rmw-fastrtps-cpp' in wheels  # rclpy cannot load without a middleware


def test_setup_env_installs_from_the_package_files_only(tmp_path):
    # A twin run from the checkout leaves its bag there: it must neither be copied into the
    # install nor change the fingerprint that decides whether to re-install.
    def source_files():
        function = f'sed -n "/^_rotor_source_files()/,/^}}/p" {ROOT}/scripts/setup_env.sh'
        script = f'ROTOR_ROOT={ROOT}; source <({function}); _rotor_source_files'
        listed = subprocess.run(['bash', '-c', script], capture_output=True, check=True).stdout
        return [name.decode() for name in listed.split(b'\0') if name]

    before = source_files()
    bag = ROOT / 'rotor_impact_sim_2026_01_01-00_00_00'
    bag.mkdir()
    try:
        (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
        after = source_files()
    finally:
        shutil.rmtree(bag)
    assert after == before
    assert './setup.py' in before and './rotor_impact_sim/__init__.py' in before
    assert './config/params.yaml' in before and './package.xml' in before
    assert not any(name.startswith(('./test/', './docs/', './.venv/')) for name in before)
