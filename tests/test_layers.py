"""The house's floors run one way: pyproject.toml's import-linter contracts hold, no two modules
import each other (directly or round a longer circle), and the contracts do fail on a
wrong import (a scratch copy of the packages with one import added against the layers).

Static analysis only (grimp reads the source; nothing is imported or compiled): ~5 s.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("experiments", "baselines", "sweeps", "netaif_jax", "envs")


def _lint_imports(cwd: str) -> subprocess.CompletedProcess:
    """`lint-imports` with the contracts in cwd/pyproject.toml, on the packages found in cwd."""
    script = os.path.join(os.path.dirname(sys.executable), "lint-imports")
    command = [script] if os.path.exists(script) else [sys.executable, "-m", "importlinter.cli"]
    env = {**os.environ, "PYTHONPATH": cwd}   # the copy's packages, not the installed ones
    return subprocess.run(command + ["--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_import_contracts_hold():
    result = _lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout and "BROKEN" not in result.stdout


def _strongly_connected(graph) -> list:
    """Tarjan's strongly connected components of size > 1 (the import circles) of grimp's graph."""
    index, low, stack, on_stack, circles = {}, {}, [], set(), []
    counter = [0]

    def visit(module):
        index[module] = low[module] = counter[0]
        counter[0] += 1
        stack.append(module)
        on_stack.add(module)
        for imported in graph.find_modules_directly_imported_by(module):
            if imported not in index:
                visit(imported)
                low[module] = min(low[module], low[imported])
            elif imported in on_stack:
                low[module] = min(low[module], index[imported])
        if low[module] == index[module]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == module:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return circles


def test_no_import_circles_between_modules_or_packages():
    """Every import counts, function-level ones included (grimp sees them as the interpreter would)."""
    import grimp
    graph = grimp.build_graph(*PACKAGES, cache_dir=None)
    assert _strongly_connected(graph) == []
    # And between the top-level packages: a package never imports one above it.
    order = {name: level for level, names in enumerate(
        [("experiments",), ("baselines", "sweeps"), ("netaif_jax",), ("envs",)]) for name in names}
    upward = sorted({(a, b) for a in PACKAGES for b in PACKAGES if a != b and order[b] < order[a]
                     and graph.direct_import_exists(importer=a, imported=b, as_packages=True)})
    assert upward == []
    sideways = graph.direct_import_exists(importer="baselines", imported="sweeps", as_packages=True) or \
        graph.direct_import_exists(importer="sweeps", imported="baselines", as_packages=True)
    assert not sideways


@pytest.mark.parametrize("importer, line, broken", [
    ("envs/config_util.py", "from netaif_jax import metrics", "Layers"),            # the env knowing NetAIF
    ("netaif_jax/api.py", "from baselines import methods", "Layers"),               # the core importing a user
    ("sweeps/store.py", "from baselines import methods", "independent"),            # siblings that must not meet
    ("netaif_jax/api.py", "from experiments.cli import run", "Layers"),             # an API importing its CLI
])
def test_contracts_fail_on_a_wrong_import(tmp_path, importer, line, broken):
    """A check that cannot fail checks nothing: in a scratch copy, one import against the layers
    breaks the contract it should."""
    for package in PACKAGES:
        shutil.copytree(os.path.join(ROOT, package), tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(os.path.join(ROOT, "pyproject.toml"), tmp_path / "pyproject.toml")
    with open(tmp_path / importer, "a") as f:
        f.write(f"\n{line}  # deliberately wrong\n")
    result = _lint_imports(str(tmp_path))
    assert result.returncode != 0, result.stdout
    report = result.stdout
    assert "BROKEN" in report and broken in report.split("Broken contracts")[-1]
    module = importer[:-3].replace("/", ".")
    assert module in report   # it names the offending module
