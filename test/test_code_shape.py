"""The shape of the package sources: thin nodes and short functions (issue 28).

Every ``node.py`` in src/*/ holds at most NODE_LINES lines (parameters, topics,
timers and ``main``; the work is in the pure cores), and no function or method in
src/*/balancin_*/*.py is longer than FUNCTION_LINES lines, counted from its first
statement after the docstring to its last line.  Each test names every offender.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODE_LINES = 350
FUNCTION_LINES = 60


def _functions(tree):
    """(qualified name, body lines without the docstring) of every function in ``tree``."""
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            name = prefix
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f'{prefix}{child.name}.'
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                body = child.body
                if len(body) > 1 and isinstance(body[0], ast.Expr):
                    if isinstance(body[0].value, ast.Constant) and isinstance(
                        body[0].value.value, str
                    ):
                        body = body[1:]
                out.append((name[:-1], child.end_lineno - body[0].lineno + 1))
            visit(child, name)

    visit(tree, '')
    return out


def test_every_node_module_is_thin():
    nodes = sorted(ROOT.glob('src/*/balancin_*/node.py'))
    assert nodes, 'no node.py found'
    sizes = {p.relative_to(ROOT).as_posix(): len(p.read_text().splitlines()) for p in nodes}
    fat = {p: n for p, n in sizes.items() if n > NODE_LINES}
    assert not fat, f'node.py over {NODE_LINES} lines: {fat}'


def test_no_function_is_longer_than_the_limit():
    sources = sorted(ROOT.glob('src/*/balancin_*/*.py'))
    assert sources, 'no package source found'
    long = []
    for path in sources:
        for name, n in _functions(ast.parse(path.read_text())):
            if n > FUNCTION_LINES:
                long.append(f'{path.relative_to(ROOT).as_posix()}:{name} {n} lines')
    assert not long, f'functions over {FUNCTION_LINES} lines (docstring not counted): {long}'


def test_the_counter_sees_docstrings_and_nesting():
    """The measure itself: the docstring is left out, nested functions are named."""
    src = 'def f():\n    """Doc.\n\n    More."""\n    a = 1\n    return a\n\n'
    src += 'class C:\n    def m(self):\n        def inner():\n            pass\n        return 1\n'
    assert dict(_functions(ast.parse(src))) == {'f': 2, 'C.m': 3, 'C.m.inner': 1}
