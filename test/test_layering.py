"""The package's layers: no import cycles, and no rclpy outside the nodes."""

import ast
from pathlib import Path
import subprocess
import sys

PACKAGE = Path(__file__).resolve().parent.parent / 'tethered_ukf'


def module_name(path):
    parts = path.relative_to(PACKAGE.parent).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def top_level_imports(path):
    """Return the package modules ``path`` imports when it is imported (not lazily)."""
    name = module_name(path)
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = set()
    # module-level statements, and those in module-level if/try blocks, run at import
    statements = list(ast.parse(path.read_text(encoding='utf-8')).body)
    while statements:
        node = statements.pop()
        if isinstance(node, (ast.If, ast.Try)):
            statements.extend(node.body + node.orelse + getattr(node, 'finalbody', [])
                              + [s for h in getattr(node, 'handlers', []) for s in h.body])
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                module = '.'.join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            found.add(module)
            found.update(f'{module}.{a.name}' for a in node.names)
    return found


def import_graph():
    """Return module -> the package modules it imports (its own parent packages aside)."""
    modules = {module_name(p): p for p in PACKAGE.rglob('*.py')}
    # A package is initialised before its submodules run, so ``from . import x`` in one of
    # them depends on x, not on the package being initialised.
    return {name: {m for m in top_level_imports(path)
                   if m in modules and m != name and not name.startswith(m + '.')}
            for name, path in modules.items()}


def cycles(graph):
    """Return the import cycles of ``graph`` (each as the path that closes it)."""
    found, state = [], {}

    def visit(name, path):
        state[name] = 'open'
        for dep in sorted(graph[name]):
            if state.get(dep) == 'open':
                found.append(path[path.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, path + [dep])
        state[name] = 'done'

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    return found


def test_the_package_has_no_import_cycles():
    graph = import_graph()
    # the estimator's parts are found (the graph is the package's, not empty)
    assert {'tethered_ukf.settings', 'tethered_ukf.validation', 'tethered_ukf.noise',
            'tethered_ukf.gating'} <= graph['tethered_ukf.estimator']
    assert cycles(graph) == []


def test_the_cycle_search_finds_a_cycle():
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}
    assert cycles(graph) == [['a', 'b', 'c', 'a']]


def test_the_estimator_layer_imports_no_rclpy_and_sits_below_the_nodes():
    graph = import_graph()
    maths = ('estimator', 'settings', 'validation', 'noise', 'gating', 'plausibility',
             'initialisation', 'horizon', 'fusion', 'integrity', 'outputs', 'covariance',
             'samples', 'srukf', 'srukf_kernel', 'model', 'config', 'scheduling')
    for name in maths:
        imported = graph[f'tethered_ukf.{name}']
        assert not any('.nodes' in m or '.commands' in m for m in imported), name
    code = '\n'.join(['import sys'] + [f'import tethered_ukf.{name}' for name in maths]
                     + ["print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))"])
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == '[]'
