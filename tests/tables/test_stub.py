"""The hand-written stub ``_core.pyi`` against the compiled module, the public names and their
numpydoc docstrings, and the docstring examples of ``segconsist.tables``."""

from __future__ import annotations

import ast
import doctest
import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import numpy as np
import pytest

import segconsist
from segconsist import _core

STUB = Path(segconsist.__file__).with_name("_core.pyi")


def _stub_module() -> ast.Module:
    return ast.parse(STUB.read_text(encoding="utf-8"), filename=str(STUB))


def _stub_names(tree: ast.Module) -> dict[str, ast.AST]:
    """Top-level names the stub declares (functions, classes, annotated or assigned variables),
    not the names it imports for its annotations."""
    names = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if ast.unparse(node.annotation) == "TypeAlias":
                continue  # a name for annotations only, not in the module
            names[node.target.id] = node
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    names[target.id] = node
    return names


def _module_names() -> set[str]:
    """The compiled module's public names: not underscored, plus ``__version__``."""
    names = {n for n in dir(_core) if not n.startswith("_")}
    names |= {n for n in ("__version__",) if hasattr(_core, n)}
    return names


def _stub_parameters(node: ast.FunctionDef) -> list[tuple[str, str]]:
    """(name, kind) of each parameter, in order, with inspect's kind names."""
    args = node.args
    params = [(a.arg, "POSITIONAL_ONLY") for a in args.posonlyargs]
    params += [(a.arg, "POSITIONAL_OR_KEYWORD") for a in args.args]
    if args.vararg:
        params.append((args.vararg.arg, "VAR_POSITIONAL"))
    params += [(a.arg, "KEYWORD_ONLY") for a in args.kwonlyargs]
    if args.kwarg:
        params.append((args.kwarg.arg, "VAR_KEYWORD"))
    return params


def test_stub_parses_and_the_package_is_typed():
    assert STUB.exists()
    _stub_module()
    assert STUB.with_name("py.typed").exists()


def test_every_public_name_is_in_the_stub_and_vice_versa():
    stub = set(_stub_names(_stub_module()))
    module = _module_names()
    assert module - stub == set(), "in the compiled module but not in _core.pyi"
    assert stub - module == set(), "in _core.pyi but not in the compiled module"
    if hasattr(_core, "__all__"):
        assert set(_core.__all__) <= stub


def test_stub_kinds_match_the_module():
    for name, node in _stub_names(_stub_module()).items():
        obj = getattr(_core, name)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            assert callable(obj) and not inspect.isclass(obj), name
        elif isinstance(node, ast.ClassDef):
            assert inspect.isclass(obj), name
        elif isinstance(node, ast.AnnAssign):
            # plain builtin annotations (str, int, ...) are checked by value
            annotation = ast.unparse(node.annotation)
            builtin = {"str": str, "int": int, "float": float, "bool": bool, "bytes": bytes}.get(
                annotation
            )
            if builtin is not None:
                assert isinstance(obj, builtin), f"{name}: {obj!r} is not {annotation}"


def test_function_signatures_match_the_text_signature():
    functions = [n for n in _stub_names(_stub_module()).values() if isinstance(n, ast.FunctionDef)]
    assert functions, "the stub declares no functions"
    for node in functions:
        compiled = getattr(_core, node.name)
        text = getattr(compiled, "__text_signature__", None)
        assert text, f"{node.name} has no __text_signature__"
        signature = inspect.signature(compiled)
        # `$module` / `$self` are how the text signature names the bound first argument
        got = [
            (p.name, p.kind.name)
            for p in signature.parameters.values()
            if not p.name.startswith("$")
        ]
        want = _stub_parameters(node)
        assert [n for n, _ in want] == [n for n, _ in got], f"{node.name}: parameter names differ"
        assert len(want) == len(got), f"{node.name}: parameter count differs"
        # A stub may declare a parameter positional-only where the function also accepts keywords,
        # never the other way round.
        for (name, kind_stub), (_, kind_mod) in zip(want, got):
            assert kind_stub == kind_mod or (kind_stub, kind_mod) == (
                "POSITIONAL_ONLY",
                "POSITIONAL_OR_KEYWORD",
            ), name
        # defaults in the stub (written `= ...`) exactly where the module has them
        stub_defaults = len(node.args.defaults) + sum(d is not None for d in node.args.kw_defaults)
        module_defaults = sum(
            p.default is not inspect.Parameter.empty for p in signature.parameters.values()
        )
        assert stub_defaults == module_defaults, f"{node.name}: defaults differ"


def _aliases(tree: ast.Module) -> dict[str, str]:
    """The stub's type aliases: name -> the annotation they stand for."""
    return {
        node.target.id: ast.unparse(node.value)
        for node in tree.body
        if isinstance(node, ast.AnnAssign)
        and ast.unparse(node.annotation) == "TypeAlias"
        and isinstance(node.target, ast.Name)
    }


def _class_fields(node: ast.ClassDef) -> dict[str, tuple[str, str]]:
    """name -> (annotation, the docstring that follows it) of each annotated attribute."""
    fields = {}
    body = node.body
    for k, item in enumerate(body):
        if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
            doc = ""
            if k + 1 < len(body) and isinstance(body[k + 1], ast.Expr):
                value = body[k + 1].value
                if isinstance(value, ast.Constant) and isinstance(value.value, str):
                    doc = value.value
            fields[item.target.id] = (ast.unparse(item.annotation), doc)
    return fields


def _kernel_call(node: ast.FunctionDef, a, b, frames, frame_len, masks=None):
    """Call contingency_frames by keyword with the stub's own parameter names (an unknown one
    would raise)."""
    kwargs = {
        "dtype": {np.dtype(np.uint16): "u16", np.dtype(np.int64): "i64"}[a.dtype],
        "a": [a],
        "b": [b],
        "frames_per_item": [frames],
        "frame_len": frame_len,
        "masks": masks,
        "ignore_a": [],
        "ignore_b": [],
        "threads": 1,
        "strategy": "auto",
    }
    return _core.contingency_frames(**{p: kwargs[p] for p, _ in _stub_parameters(node)})


def test_contingency_frames_returns_what_the_stub_says():
    tree = _stub_module()
    names = _stub_names(tree)
    node = names["contingency_frames"]
    assert ast.unparse(node.returns) == "FrameTables"
    a = np.array([1, 1, 2, 2, 3, 0], np.uint16)
    out = _kernel_call(node, a, a, 1, 6)
    assert type(out) is _core.FrameTables
    assert out.intersections.tolist() == [1, 2, 2, 1]  # intersections of (0,0) (1,1) (2,2) (3,3)
    assert "FrameTables(1 frames, 4 pairs" in repr(out)


def test_frame_tables_fields_are_the_stubs_with_their_dtypes_and_shapes():
    """Every field of the compiled FrameTables is declared in the stub with a docstring that
    gives its shape, and a real result has the dtype and the shape the stub says."""
    tree = _stub_module()
    names = _stub_names(tree)
    aliases = _aliases(tree)
    assert set(aliases) == {"Labels", "Int64s"}
    fields = _class_fields(names["FrameTables"])
    compiled = {n for n in dir(_core.FrameTables) if not n.startswith("_")}
    assert set(fields) == compiled
    # the arrays, and the strategy that counted each frame
    strategies = fields.pop("strategies")
    assert strategies[0] == "tuple[str, ...] | None"
    assert len(fields) == 12
    # overlap.py reads the kernel's result by FrameOverlaps' column names
    assert set(fields) == set(importlib.import_module("segconsist.tables")._COLUMNS)
    # two frames of 2 x 3 pixels, int64 labels (some negative), with a mask
    a = np.array([[[5, 5, -1], [5, 7, 7]], [[0, 0, 0], [0, 0, 3]]], np.int64)
    b = np.array([[[2, 2, 2], [9, 9, 2]], [[4, 4, 1], [1, 1, 1]]], np.int64)
    mask = np.ones((2, 2, 3), bool)
    mask[1, 0, 0] = False
    node = names["contingency_frames"]
    out = _kernel_call(node, a.reshape(-1), b.reshape(-1), 2, 6, [mask.reshape(-1)])
    sizes = {
        "P": len(out.intersections),
        "T": 2,
        "A": len(out.labels_a),
        "B": len(out.labels_b),
    }
    assert sizes == {"P": 8, "T": 2, "A": 5, "B": 4}
    assert isinstance(out.strategies, tuple) and len(out.strategies) == sizes["T"]
    assert set(out.strategies) <= {"runs", "dense", "sort"}
    for name, (annotation, doc) in fields.items():
        value = getattr(out, name)
        assert isinstance(value, np.ndarray), name
        assert annotation in aliases, f"{name}: annotate with Labels or Int64s, not {annotation}"
        want_dtype = np.dtype(np.int64)  # Int64s, and the labels of this int64 call
        assert value.dtype == want_dtype, name
        match = re.match(r"\(([A-Z](?: \+ 1)?),\) (labels|int64): \S", doc)
        assert match, f"{name}: the docstring must start with its shape and dtype: {doc!r}"
        shape, kind = match.groups()
        assert kind == ("labels" if annotation == "Labels" else "int64"), name
        assert value.shape == (eval(shape, {}, sizes),), name
    # the content the docstrings describe, for frame 1 (index and offsets are global)
    p0, p1 = out.pair_offsets[1:3]
    a0, a1 = out.label_offsets_a[1:3]
    assert out.labels_a[a0:a1].tolist() == [0, 3]
    assert out.areas_a[a0:a1].tolist() == [4, 1]
    assert out.labels_a[out.index_a[p0:p1]].tolist() == out.pairs_a[p0:p1].tolist()
    assert out.labels_b[out.index_b].tolist() == out.pairs_b.tolist()
    assert list(zip(out.pairs_a[p0:p1], out.pairs_b[p0:p1], out.intersections[p0:p1])) == [
        (0, 1, 3),
        (0, 4, 1),
        (3, 1, 1),
    ]
    # the label dtype follows the call's dtype code
    u = np.array([1, 2, 2], np.uint16)
    out16 = _kernel_call(node, u, u, 1, 3)
    for name, (annotation, _) in fields.items():
        want = np.uint16 if annotation == "Labels" else np.int64
        assert getattr(out16, name).dtype == want, name


# ------------------------------------------------------------------------- public names


#: Every public module: the numpydoc check covers the names each lists in __all__.
PUBLIC_MODULES = (
    "segconsist",
    "segconsist.tables",
    "segconsist.analysis",
    "segconsist.calibration",
    "segconsist.objects",
    "segconsist.io",
    "segconsist.plot",
    "segconsist.report",
    "segconsist.harness",
    "segconsist.dask",
    "segconsist.compat.skimage",
    "segconsist.compat.sklearn",
    "segconsist.compat.stardist",
    "segconsist.compat.cellpose",
    "segconsist.compat.coco",
    "segconsist.compat.davis",
)


def _public_objects():
    seen = set()
    for module_name in PUBLIC_MODULES:
        module = importlib.import_module(module_name)
        for name in module.__all__:
            obj = getattr(module, name)
            if (inspect.isfunction(obj) or inspect.isclass(obj)) and id(obj) not in seen:
                seen.add(id(obj))
                yield f"{module_name}.{name}", obj


def _sections(doc: str) -> list[str]:
    """numpydoc section titles: a line of text underlined by dashes of the same length."""
    return [
        title
        for title, rule in re.findall(r"^([A-Z][A-Za-z ]*)\n(-+)$", doc, re.MULTILINE)
        if len(rule) == len(title)
    ]


def test_all_names_exist():
    assert len(set(segconsist.__all__)) == len(segconsist.__all__), "duplicates in __all__"
    missing = [n for n in segconsist.__all__ if not hasattr(segconsist, n)]
    assert missing == []
    for name in ("overlap", "overlap_frames", "Overlap", "FrameOverlaps"):
        assert name in segconsist.__all__


@pytest.mark.parametrize(
    "name, obj", list(_public_objects()), ids=[n for n, _ in _public_objects()]
)
def test_public_api_has_numpydoc_docstrings(name, obj):
    doc = inspect.getdoc(obj)
    assert doc, f"{name} has no docstring"
    summary = doc.splitlines()[0]
    assert summary.strip() and not summary.startswith(" "), f"{name}: no one-line summary"
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        return  # an exception's docstring says when it is raised; it has no parameters
    sections = _sections(doc)
    assert {"Parameters", "Attributes"} & set(sections), (
        f"{name}: no Parameters or Attributes section ({sections})"
    )
    if inspect.isfunction(obj):
        assert {"Returns", "Yields"} & set(sections), f"{name}: no Returns or Yields section"
        # every parameter of the signature is described
        params_block = doc.split("Parameters\n----------\n", 1)[1]
        params_block = re.split(
            r"^[A-Z][A-Za-z ]*\n-+$", params_block, maxsplit=1, flags=re.MULTILINE
        )[0]
        described = {
            n.strip().lstrip("*")
            for line in re.findall(r"^(\*{0,2}\w[\w, *]*?)(?: :.*)?$", params_block, re.MULTILINE)
            for n in line.split(",")
        }
        params = [p for p in inspect.signature(obj).parameters if not p.startswith("_")]
        undocumented = [p for p in params if p.lstrip("*") not in described]
        assert undocumented == [], f"{name}: parameters not in the docstring: {undocumented}"


def _package_modules():
    # __main__ runs the command when imported
    found = pkgutil.walk_packages(segconsist.__path__, "segconsist.")
    return sorted(m.name for m in found if m.name != "segconsist.__main__")


@pytest.mark.parametrize("module_name", _package_modules())
def test_docstring_examples_pass(module_name, tmp_path, monkeypatch):
    # every module's examples run (a file the examples write lands in tmp_path)
    monkeypatch.chdir(tmp_path)
    module = importlib.import_module(module_name)
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS)
    failed = []
    for test in doctest.DocTestFinder().find(module):
        if test.examples and runner.run(test, out=lambda _: None).failed:
            failed.append(test.name)
    assert failed == [], f"docstring examples that fail: {failed}"


def test_the_examples_of_the_tables_run():
    module = importlib.import_module("segconsist.tables")
    assert sum(len(t.examples) for t in doctest.DocTestFinder().find(module)) > 0
