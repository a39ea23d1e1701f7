"""The floor plan of the package, read from its source: which room may import which.

Every module of ``python/segconsist`` belongs to a room with a rank, and a module may import
only from rooms of its rank or lower. The ranks, low to high (data flows this way: frames ->
tables -> analysis -> (report, job) -> cli):

====  ============================================================  ==========================
rank  rooms                                                         concern
====  ============================================================  ==========================
0     ``_core``, ``_shared``                                        kernel, shared helpers
1     ``tables``                                                    contingency tables
2     ``_analysis``, ``analysis``, ``objects``                      scores, Table 1, objects
3     ``_frames``, ``io``                                           reading frames
4     ``calibration``                                               against ground truth
5     ``_report``, ``report``, ``plot``                             figures and the page
6     ``_job``, ``harness``, the package itself                     the compare job
7     ``dask``                                                      Dask arrays
8     ``compat``, ``_tracking``                                     drop-in scorers
9     ``cli``, ``__main__``, ``_job/*_command.py``                  the command line
====  ============================================================  ==========================

A subcommand module (``_job/<name>_command.py``) runs a drop-in of ``compat`` and so ranks with
the command line. A few arrows are refused even where the ranks would allow them (``FORBIDDEN``).
Imports are read with ``ast`` (function-level ones included); nothing is imported.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "python" / "segconsist"

RANKS = {
    "_core": 0,
    "_shared": 0,
    "tables": 1,
    "_analysis": 2,
    "analysis": 2,
    "objects": 2,
    "_frames": 3,
    "io": 3,
    "calibration": 4,
    "_report": 5,
    "report": 5,
    "plot": 5,
    "_job": 6,
    "harness": 6,
    "": 6,  # the package itself (its __init__ imports the harness)
    "dask": 7,
    "compat": 8,
    "_tracking": 8,
    "cli": 9,
    "__main__": 9,
}
COMMAND_RANK = RANKS["cli"]

#: Arrows refused although the ranks allow them: (importer prefix, imported prefix, why).
FORBIDDEN = [
    ("segconsist._job.journal", "segconsist._report", "storage imports no report code"),
    ("segconsist._job.journal", "segconsist.report", "storage imports no report code"),
    ("segconsist._job.journal", "segconsist.plot", "storage imports no report code"),
    ("segconsist._job.settings", "segconsist._job.", "the options import no job"),
    ("segconsist._job.settings", "segconsist.dask", "the options import no dask"),
    ("segconsist.io", "segconsist._core", "io reads files through _frames.decoding"),
]

#: Packages that may be missing (extras) or are platform-specific: the only imports a function
#: may hold, so that ``import segconsist`` works without them.
OPTIONAL = {
    "pandas",
    "matplotlib",
    "scipy",
    "dask",
    "distributed",
    "tqdm",
    "PIL",
    "tifffile",
    "zarr",
    "pyarrow",
    "fcntl",  # POSIX only
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def rank_of(module: str) -> int:
    inner = module.split(".")[1:]
    if len(inner) >= 2 and inner[0] == "_job" and inner[-1].endswith("_command"):
        return COMMAND_RANK
    room = inner[0] if inner else ""
    if room not in RANKS:
        raise AssertionError(f"{module}: in no room of the floor plan; add it to RANKS")
    return RANKS[room]


def package_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = package_modules()


def imported_modules(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """The segconsist modules an import statement reaches (``from . import x`` reaches the
    submodule ``x`` where there is one, else the package)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names if alias.name.split(".")[0] == "segconsist"]
    assert isinstance(node, ast.ImportFrom)
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - node.level + 1]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    if target.split(".")[0] != "segconsist":
        return []
    reached = []
    for alias in node.names:
        sub = f"{target}.{alias.name}"
        reached.append(sub if sub in MODULES or sub == "segconsist._core" else target)
    return reached


def function_level_imports(tree: ast.AST):
    for outer in ast.walk(tree):
        if isinstance(outer, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(outer):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    yield node


def all_imports():
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in imported_modules(node, module, path.name == "__init__.py"):
                    yield module, path, node, target


def test_every_module_has_a_room():
    for module in MODULES:
        rank_of(module)


@pytest.mark.slow
def test_no_room_imports_a_higher_one():
    wrong = [
        f"{path.relative_to(PACKAGE)}:{node.lineno}: {module} (rank {rank_of(module)}) imports "
        f"{target} (rank {rank_of(target)})"
        for module, path, node, target in all_imports()
        if rank_of(target) > rank_of(module)
    ]
    assert not wrong, "imports against the floor plan:\n" + "\n".join(wrong)


@pytest.mark.slow
def test_no_forbidden_arrow():
    wrong = [
        f"{path.relative_to(PACKAGE)}:{node.lineno}: {module} imports {target} ({why})"
        for module, path, node, target in all_imports()
        for importer, imported, why in FORBIDDEN
        if module.startswith(importer) and target.startswith(imported) and target != module
    ]
    assert not wrong, "\n".join(wrong)


@pytest.mark.slow
def test_function_level_imports_are_optional_dependencies_only():
    wrong = []
    for path in MODULES.values():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in function_level_imports(tree):
            names = (
                [alias.name for alias in node.names]
                if isinstance(node, ast.Import)
                else [("." * node.level) + (node.module or "")]
            )
            for name in names:
                if name.split(".")[0] not in OPTIONAL:
                    wrong.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: import {name}")
    assert not wrong, "imports inside functions that belong at the top:\n" + "\n".join(wrong)


def test_no_private_module_loose_at_the_top():
    loose = [p.name for p in PACKAGE.glob("_*.py") if p.name not in ("__init__.py", "__main__.py")]
    assert not loose, f"private modules outside a room: {loose}"


@pytest.mark.parametrize("room", sorted(p.parent.name for p in PACKAGE.glob("_*/__init__.py")))
def test_each_room_says_its_concern_and_what_it_may_import(room):
    doc = ast.get_docstring(ast.parse((PACKAGE / room / "__init__.py").read_text()))
    assert doc and "May import" in doc, (
        f"{room}/__init__.py: say its concern and what it may import"
    )


def test_the_checker_catches_an_upward_import(tmp_path):
    # the rules above must be able to fail: a module of the tables importing the job does
    node = ast.parse("from ._job import settings").body[0]
    (target,) = imported_modules(node, "segconsist.tables", is_package=False)
    assert target == "segconsist._job.settings"
    assert rank_of(target) > rank_of("segconsist.tables")
    inner = ast.parse("def f():\n    import json\n")
    assert [n.names[0].name for n in function_level_imports(inner)] == ["json"]


@pytest.mark.slow
def test_the_package_imports_without_its_optional_dependencies():
    # what the function-level rule is for: the top of every module imports with numpy alone
    blocked = sorted(OPTIONAL - {"fcntl"})
    code = (
        "import sys\n"
        f"for name in {blocked!r}: sys.modules[name] = None\n"
        "import segconsist, segconsist.io, segconsist.objects, segconsist.plot, "
        "segconsist.report, segconsist.harness, segconsist.cli, segconsist.calibration\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
