"""The workspace layout contract (issue: one layer per package).

Checked statically, from the sources: package manifests declare every
balancin package they import and form a DAG, no balancin import hides inside
a function, the graph's topic names are literals only in balancin_common.graph,
no package holds much more than a third of the code, and every relative link
in the Markdown documentation resolves.
"""

import ast
import graphlib
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from balancin_common import graph
from balancin_kf.kinds import KINDS

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in ROOT.glob('src/*/package.xml'))


def _sources(pkg):
    return sorted((ROOT / 'src' / pkg / pkg).rglob('*.py'))


def _manifest_deps(pkg) -> set[str]:
    tree = ET.parse(ROOT / 'src' / pkg / 'package.xml')
    tags = ('depend', 'exec_depend', 'build_depend')
    return {e.text.strip() for t in tags for e in tree.getroot().iter(t)}


def _imports(path):
    """(top-level package, is inside a function) of every import in a file."""
    tree = ast.parse(path.read_text())
    out = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                out.extend([(a.name.split('.')[0], in_function) for a in child.names])
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                out.append((child.module.split('.')[0], in_function))
            visit(child, inner)

    visit(tree, False)
    return out


def test_the_six_packages_exist():
    assert PACKAGES == [
        'balancin_analysis',
        'balancin_bringup',
        'balancin_common',
        'balancin_imu',
        'balancin_kf',
        'balancin_sim',
    ]


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_imported_balancin_package_is_declared(pkg):
    declared = _manifest_deps(pkg)
    for path in _sources(pkg):
        for top, _ in _imports(path):
            if top.startswith('balancin_') and top != pkg:
                assert top in declared, (
                    f'{path.relative_to(ROOT)} imports {top}, not declared in {pkg}/package.xml'
                )


@pytest.mark.parametrize('pkg', PACKAGES)
def test_no_balancin_import_hidden_in_a_function(pkg):
    for path in _sources(pkg):
        hidden = [top for top, in_fn in _imports(path) if in_fn and top.startswith('balancin_')]
        assert not hidden, f'{path.relative_to(ROOT)} imports {hidden} inside a function'


def test_package_dependencies_form_a_dag_with_common_at_the_bottom():
    deps = {p: _manifest_deps(p) & set(PACKAGES) for p in PACKAGES}
    order = list(graphlib.TopologicalSorter(deps).static_order())  # raises CycleError
    assert order[0] == 'balancin_common' and order[-1] == 'balancin_bringup'
    assert not any('balancin_bringup' in d for d in deps.values())
    assert deps['balancin_common'] == set()


def test_colcon_sees_the_same_dag():
    colcon = shutil.which('colcon')
    if colcon is None:
        pytest.skip('colcon not on PATH (run through ./env.sh)')
    r = subprocess.run(
        [colcon, 'list', '--topological-order', '--names-only', '--base-paths', str(ROOT / 'src')],
        capture_output=True,
        text=True,
        check=True,
    )
    names = r.stdout.split()
    assert sorted(names) == PACKAGES
    for pkg in PACKAGES:
        for dep in _manifest_deps(pkg) & set(PACKAGES):
            assert names.index(dep) < names.index(pkg), (dep, pkg)


def test_no_package_holds_much_more_than_a_third_of_the_code():
    lines = {p: sum(len(f.read_text().splitlines()) for f in _sources(p)) for p in PACKAGES}
    total = sum(lines.values())
    for pkg, n in lines.items():
        assert n <= 0.38 * total, f'{pkg}: {n} of {total} lines'


def _string_constants(tree):
    """Every str constant that is not a docstring."""
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    return [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings
    ]


def test_topic_names_are_literals_only_in_the_graph_contract():
    names = {t.name.strip('/') for t in graph.TOPICS if '/' in t.name.strip('/')}
    offenders = []
    for pkg in PACKAGES:
        for path in _sources(pkg):
            if path.name == 'graph.py':
                continue
            for node in _string_constants(ast.parse(path.read_text())):
                words = re.findall(r'[\w/]+', node.value)
                if any(w.strip('/') in names for w in words):
                    offenders.append(f'{path.relative_to(ROOT)}:{node.lineno} {node.value!r}')
    assert not offenders, '\n'.join(offenders)


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')


def _anchors(md: Path) -> set[str]:
    return {_slug(m) for m in re.findall(r'^#+\s+(.*)$', md.read_text(), flags=re.M)}


DOCS = [
    ROOT / 'README.md',
    *sorted((ROOT / 'docs').glob('*.md')),
    *sorted(ROOT.glob('src/*/README.md')),
    ROOT / 'examples' / 'README.md',
]


@pytest.mark.parametrize('md', DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(md):
    text = re.sub(r'```.*?```', '', md.read_text(), flags=re.S)  # code blocks are not links
    broken = []
    for target in re.findall(r'\]\(([^)\s]+)(?:\s+"[^"]*")?\)', text):
        if re.match(r'[a-z]+:', target):
            continue  # http:, https:, mailto:
        path, _, anchor = target.partition('#')
        dest = (md.parent / path).resolve() if path else md
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == '.md' and anchor not in _anchors(dest):
            broken.append(target)
    assert not broken, f'{md.relative_to(ROOT)}: {broken}'


def test_readme_is_the_short_front_door():
    text = (ROOT / 'README.md').read_text()
    assert len(text.splitlines()) <= 260
    for needle in ('make demo', 'make test', 'ros2 topic echo', 'balancin_launch', 'docs/'):
        assert needle in text, needle


def test_the_docs_kind_table_follows_the_registry():
    """docs/kalman-filter.md lists every registered kind with its states and NIS dof, and
    the README's --filters row names every kind."""
    text = (ROOT / 'docs' / 'kalman-filter.md').read_text()
    rows = dict(re.findall(r'^\| `(\w+)` \| (.*?) \|', text, flags=re.M))
    for name, k in KINDS.items():
        assert name in rows, f'docs/kalman-filter.md has no row for kind {name}'
        table = re.search(rf'^\| `{name}` \| [^|]*\((\d)\) \| (\d) \|', text, flags=re.M)
        assert table, name
        assert (int(table[1]), int(table[2])) == (k.nees_dof, k.nis_dof), name
    readme = (ROOT / 'README.md').read_text()
    row = next(line for line in readme.splitlines() if line.startswith('| `--filters LIST`'))
    assert all(f'`{name}`' in row for name in KINDS), row
