"""Every link and every repository path the documentation names resolves.

The pages are README.md, CHANGELOG.rst and docs/*.md. Checked:
- relative links, Markdown `[text](target)` and reStructuredText `text <target>`_: the file
  exists, and a `#anchor` names a heading of the page it points to (GitHub's anchors);
- repository paths in code (`rotor_impact_sim/core/realtime.py`, `config/*.yaml`, `test/`,
  in code spans and code blocks): they exist, and a `.py` path is written from the root;
- Python module paths (`python -m rotor_impact_sim.bag.repair`,
  `from rotor_impact_sim.bag import BagReader`): the module exists, and a name taken from it
  is defined there; a module run with `-m` can be run.
So a file or module that moves cannot leave a page pointing at where it was.
"""

from pathlib import Path
import re
from xml.etree import ElementTree

from catkin_pkg.changelog import get_changelog_from_path
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / 'README.md', ROOT / 'CHANGELOG.rst', *(ROOT / 'docs').glob('*.md')])
PACKAGE = 'rotor_impact_sim'
README_MAX_LINES = 250

FENCE = re.compile(r'^```.*?^```[ \t]*$', re.S | re.M)
INDENTED_BLOCK = re.compile(r'(?:^\n)((?:^(?: {4}|\t).*\n?)+)', re.M)
MD_CODE_SPAN = re.compile(r'(`+)(.+?)\1', re.S)
MD_LINK = re.compile(r'!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(([^()\s]+)(?:\s+"[^"]*")?\)')
RST_LINK = re.compile(r'`[^`<]*<([^<>`]+)>`__?')
RST_LITERAL = re.compile(r'``(.+?)``', re.S)
MODULE_PATH = re.compile(rf'\b{PACKAGE}(?:\.[A-Za-z_]\w*)+')
# What a word of code is stripped of before it is taken as a path.
WORD_EDGES = '\'"()[]{},;:`'


# What the programs, the scripts and colcon write into a checkout: the pages' examples name
# files there (runs/today/today_0.mcap) that are not the repository's.
OUTPUT_FOLDERS = {'.git', '.venv', 'runs', 'results', 'build', 'install', 'log'}


def top_level_entries():
    """Return the names at the repository's root that a path may start with."""
    return {entry.name for entry in ROOT.iterdir()
            if entry.name not in OUTPUT_FOLDERS and not entry.name.endswith('.egg-info')}


def split_code(page):
    """Return (prose, code) of a page: code blocks and code spans apart from the rest."""
    text = page.read_text()
    code = []

    def keep(match):
        code.append(match.group(0))
        return '\n' * match.group(0).count('\n')

    if page.suffix == '.rst':
        text = RST_LITERAL.sub(keep, text)
        return text, code
    text = FENCE.sub(keep, text)
    text = INDENTED_BLOCK.sub(lambda match: '\n' + keep(match), text)
    text = MD_CODE_SPAN.sub(keep, text)
    return text, code


def github_anchor(heading):
    """Return the anchor GitHub gives a Markdown heading."""
    text = re.sub(r'`([^`]*)`', r'\1', heading.strip()).lower()
    text = re.sub(r'\[([^\]]*)\]\([^)]*\)', r'\1', text)
    text = re.sub(r'[^\w\- ]', '', text)
    return text.replace(' ', '-')


def anchors(page):
    """Return the anchors of a page's headings (numbered as GitHub numbers repeats)."""
    prose = FENCE.sub('', page.read_text())
    found = set()
    for heading in re.findall(r'^#{1,6}[ \t]+(.+?)[ \t#]*$', prose, re.M):
        anchor = github_anchor(heading)
        number = 0
        while (f'{anchor}-{number}' if number else anchor) in found:
            number += 1
        found.add(f'{anchor}-{number}' if number else anchor)
    return found


def links(page):
    """Return the relative link targets of a page, code left out."""
    prose, _ = split_code(page)
    pattern = RST_LINK if page.suffix == '.rst' else MD_LINK
    return [target for target in pattern.findall(prose)
            if not re.match(r'[a-z][a-z0-9+.-]*:', target)]


def link_problem(page, target):
    """Return why a link of a page does not resolve, or None."""
    path_part, _, anchor = target.partition('#')
    destination = (page.parent / path_part).resolve() if path_part else page
    if not destination.exists():
        return f'{target}: no such file {destination}'
    if anchor:
        if destination.suffix != '.md':
            return f'{target}: an anchor into a page that is not Markdown'
        if anchor not in anchors(destination):
            return f'{target}: {destination.name} has no heading with anchor #{anchor}'
    return None


def code_words(page):
    """Return the words of a page's code, edges stripped."""
    _, code = split_code(page)
    return [word.lstrip(WORD_EDGES).rstrip(WORD_EDGES + '.') for block in code
            for word in block.split()]


def path_problem(word, roots):
    """Return why a word of code that names a repository path does not resolve, or None."""
    path = word[2:] if word.startswith('./') else word
    if '/' not in path or '<' in path or '...' in path or '$' in path:
        return None
    first, last = path.split('/')[0], path.rstrip('/').split('/')[-1]
    if first not in roots:
        if path.endswith('.py') and not path.startswith(('/', '~', '<')):
            return f'{word}: write a module path from the repository root'
        return None
    if '*' in path:
        return None if list(ROOT.glob(path)) else f'{word}: matches nothing'
    if not (path.endswith('/') or '.' in last):
        return None  # a name such as the hardware_id rotor_impact_sim/machine1, not a path
    return None if (ROOT / path).exists() else f'{word}: no such file or directory'


def module_file(dotted):
    """Return the source of a dotted module name, or None."""
    path = ROOT.joinpath(*dotted.split('.'))
    for candidate in (path.with_suffix('.py'), path / '__init__.py'):
        if candidate.is_file():
            return candidate
    return None


def defines(source, name):
    """Return whether a module's source defines or imports a name at its top level."""
    return bool(re.search(rf'^(?:(?:async\s+)?def|class)\s+{name}\b|^{name}\b\s*[:=]|'
                          rf'^(?:from\s+\S+\s+)?import\s+(?:\([^)]*|[^\n]*)\b{name}\b',
                          source.read_text(), re.M))


def module_problem(dotted, imported_names=(), run=False):
    """Return why a dotted module reference does not resolve, or None."""
    parts = dotted.split('.')
    for split in range(len(parts), 0, -1):
        source = module_file('.'.join(parts[:split]))
        if source is not None:
            break
    else:
        return f'{dotted}: no such module'
    rest = parts[split:]
    if run:
        if source.name == '__init__.py':
            runs = (source.parent / '__main__.py').is_file()
        else:
            runs = "__name__ == '__main__'" in source.read_text()
        if rest or not runs:
            return f'python -m {dotted}: not a module that runs'
    if len(rest) > 1:
        return f'{dotted}: {".".join(parts[:split + 1])} is not a module'
    for name in rest + list(imported_names):
        if not defines(source, name):
            return f'{dotted}: {source.relative_to(ROOT)} has no {name}'
    return None


def module_references(page):
    """Return (dotted name, names imported from it, run with -m) of every module reference."""
    text = page.read_text()
    found = []
    for match in re.finditer(rf'^\s*from\s+({PACKAGE}[\w.]*)\s+import\s+([\w, ]+)', text, re.M):
        names = [name.strip() for name in match.group(2).split(',') if name.strip()]
        found.append((match.group(1), tuple(names), False))
    for match in re.finditer(rf'python3?\s+-m\s+({PACKAGE}[\w.]*)', text):
        found.append((match.group(1), (), True))
    for match in MODULE_PATH.finditer(text):
        found.append((match.group(0), (), False))
    return found


def page_id(page):
    return str(page.relative_to(ROOT))


@pytest.mark.parametrize('page', PAGES, ids=page_id)
def test_every_relative_link_resolves(page):
    problems = [problem for target in links(page)
                if (problem := link_problem(page, target))]
    assert not problems, f'{page_id(page)}: ' + '; '.join(problems)


@pytest.mark.parametrize('page', PAGES, ids=page_id)
def test_every_repository_path_in_code_exists(page):
    roots = top_level_entries()
    problems = sorted({problem for word in code_words(page)
                       if (problem := path_problem(word, roots))})
    assert not problems, f'{page_id(page)}: ' + '; '.join(problems)


@pytest.mark.parametrize('page', PAGES, ids=page_id)
def test_every_module_path_resolves(page):
    problems = sorted({problem for reference in module_references(page)
                       if (problem := module_problem(*reference))})
    assert not problems, f'{page_id(page)}: ' + '; '.join(problems)


def test_the_checks_see_what_they_check():
    """The pages link to each other and name paths and modules, so the checks are not empty."""
    readme = ROOT / 'README.md'
    assert any(target.startswith('docs/') for target in links(readme))
    assert any('#' in target for page in PAGES for target in links(page))
    assert 'rotor_impact_sim/core/realtime.py' in code_words(ROOT / 'docs' / 'nodes.md')
    assert ('rotor_impact_sim.bag.repair', (), True) in module_references(
        ROOT / 'docs' / 'recorder.md')


def test_a_dead_link_a_missing_anchor_and_a_moved_module_are_found():
    page = ROOT / 'docs' / 'nodes.md'
    assert link_problem(page, 'twin.md#no-such-heading')
    assert link_problem(page, 'no_such_page.md')
    assert link_problem(page, '../README.md#the-model') is None
    roots = top_level_entries()
    assert path_problem('rotor_impact_sim/core/no_such_module.py', roots)
    assert path_problem('core/realtime.py', roots)
    assert path_problem('rotor_impact_sim/machine1', roots) is None
    assert module_problem('rotor_impact_sim.no_such_module')
    assert module_problem('rotor_impact_sim.bag', ('NoSuchReader',))
    assert module_problem('rotor_impact_sim.core.parameters', run=True)
    assert module_problem('rotor_impact_sim.bag.repair', run=True) is None


def test_github_anchors():
    assert github_anchor('The 3D scene: `scene/markers`') == 'the-3d-scene-scenemarkers'
    assert github_anchor('4.1 Suspension stiffness: `k_1 = 1.5e6 N/m`, not 1.5e5') == (
        '41-suspension-stiffness-k_1--15e6-nm-not-15e5')
    assert github_anchor('Reading bags in Python (no ROS needed)') == (
        'reading-bags-in-python-no-ros-needed')


def test_the_readme_is_a_tour_of_at_most_250_lines():
    lines = (ROOT / 'README.md').read_text().count('\n')
    assert lines <= README_MAX_LINES, f'README.md has {lines} lines; move reference to docs/'


def test_the_changelog_is_in_the_ros_format_for_this_version():
    changelog = get_changelog_from_path(str(ROOT / 'CHANGELOG.rst'), PACKAGE)
    assert changelog is not None and changelog.package_name == PACKAGE
    versions = [version for version, _, _ in changelog.foreach_version()]
    package_xml = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert versions and versions[0] == package_xml.findtext('version')
    assert all(changelog.get_date_of_version(version) for version in versions)
    assert list(changelog.get_content_of_version(versions[0]))
