"""The package layout: which folder may import which, read from the imports themselves.

Each folder's __init__.py says what it is and what it may import; LAYERS below is the same rule
as data. The ROS-free folders are also imported in a fresh interpreter, which must not load
rclpy: a rule that only looked at the folder's own import lines would miss a ROS import one
module further down.
"""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

PACKAGE = 'rotor_impact_sim'
ROOT = Path(__file__).resolve().parents[1] / PACKAGE

# folder -> the folders its modules may import (itself always included).
LAYERS = {
    'core': set(),
    'interface': {'core'},
    'control': {'core'},
    'bag': {'core', 'interface'},
    'live': {'core', 'interface', 'bag'},
    'shadow': {'core', 'control'},
    'nodes': {'core', 'interface', 'control', 'bag', 'live', 'shadow'},
    'studies': {'core', 'interface', 'control', 'bag', 'shadow'},
    'bench': {'core', 'interface', 'control', 'bag', 'live', 'shadow', 'nodes', 'studies'},
    'tools': {'core', 'interface', 'control', 'bag', 'live', 'shadow', 'nodes', 'studies',
              'bench'},
}
ROS_FREE = ('core', 'control', 'bag', 'live', 'shadow')
ROS_MODULES = ('rclpy', 'rcl_interfaces', 'std_msgs', 'std_srvs', 'sensor_msgs',
               'diagnostic_msgs', 'visualization_msgs', 'builtin_interfaces', 'geometry_msgs')


def _folder_modules():
    """Yield (folder, path) for every module inside a folder of the package."""
    for path in sorted(ROOT.rglob('*.py')):
        parts = path.relative_to(ROOT).parts
        if len(parts) > 1:
            yield parts[0], path


def _imported_modules(path):
    """Yield the absolute names of the modules that the file imports (relative ones resolved)."""
    package = '.'.join((PACKAGE,) + path.relative_to(ROOT).parent.parts)
    tree = ast.parse(path.read_text(), str(path))
    for_type_checkers = {id(inner) for node in ast.walk(tree)
                         if isinstance(node, ast.If) and 'TYPE_CHECKING' in ast.unparse(node.test)
                         for inner in ast.walk(node)}
    for node in ast.walk(tree):
        if id(node) in for_type_checkers:
            continue  # imported for the type checker only, never at run time
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                module = '.'.join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            yield module
            # `from package import module` imports the module too
            yield from (f'{module}.{alias.name}' for alias in node.names)


def test_every_folder_is_a_known_layer():
    folders = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / '__init__.py').exists()}
    assert folders == set(LAYERS), 'a folder without a rule, or a rule without a folder'


def test_every_folder_imports_only_the_folders_below_it():
    broken = []
    for folder, path in _folder_modules():
        for module in _imported_modules(path):
            parts = module.split('.')
            if parts[0] != PACKAGE or len(parts) < 2 or parts[1] not in LAYERS:
                continue
            if parts[1] != folder and parts[1] not in LAYERS[folder]:
                broken.append(f'{path.relative_to(ROOT.parent)} imports {module}')
    assert not broken, '\n'.join(sorted(set(broken)))


def test_the_ros_free_folders_never_import_ros_directly():
    broken = [f'{path.relative_to(ROOT.parent)} imports {module}'
              for folder, path in _folder_modules() if folder in ROS_FREE
              for module in _imported_modules(path) if module.split('.')[0] in ROS_MODULES]
    assert not broken, '\n'.join(broken)


@pytest.mark.parametrize('folder', ROS_FREE)
def test_importing_a_ros_free_folder_loads_no_ros(folder):
    modules = sorted('.'.join((PACKAGE,) + path.relative_to(ROOT).with_suffix('').parts)
                     .removesuffix('.__init__')
                     for name, path in _folder_modules() if name == folder)
    probe = (f'import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n'
             f'print(sorted(m for m in sys.modules if m.split(".")[0] in {ROS_MODULES!r}))')
    loaded = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                            check=True, timeout=300).stdout.strip()
    assert loaded == '[]', f'importing {folder}/ loaded {loaded}'


def test_every_folder_says_what_it_is_and_what_it_may_import():
    for folder in LAYERS:
        docstring = ast.get_docstring(ast.parse((ROOT / folder / '__init__.py').read_text()))
        assert docstring, f'{folder}/__init__.py has no docstring'
        assert 'May import' in docstring and 'Must not import' in docstring, folder


def test_no_module_is_longer_than_500_lines():
    long = [f'{path.relative_to(ROOT.parent)}: {n} lines' for path in sorted(ROOT.rglob('*.py'))
            if (n := len(path.read_text().splitlines())) > 500]
    assert not long, '\n'.join(long)


def _module_graph():
    """Map each module of the package to the package modules it imports."""
    names = {}
    for path in ROOT.rglob('*.py'):
        dotted = '.'.join((PACKAGE,) + path.relative_to(ROOT).with_suffix('').parts)
        names[dotted.removesuffix('.__init__')] = path
    graph = {}
    for name, path in names.items():
        imported = set(_imported_modules(path))
        # `from package import module` depends on the module, not on the package's own names
        packages = {m.rpartition('.')[0] for m in imported if m in names}
        graph[name] = {m for m in imported if m in names and m != name
                       and not (m in packages and name.startswith(m + '.'))}
    return graph


def test_no_two_modules_import_each_other_even_through_others():
    graph = _module_graph()
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(node):  # Tarjan's strongly connected components
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for successor in graph[node]:
            if successor not in index:
                visit(successor)
                low[node] = min(low[node], low[successor])
            elif successor in on_stack:
                low[node] = min(low[node], index[successor])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    assert not cycles, '\n'.join(' <-> '.join(cycle) for cycle in cycles)
