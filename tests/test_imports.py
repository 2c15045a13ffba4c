"""Imports: every module imports on its own, the import graph has no circle, and
``import kitti_prep`` stays light (``kitti-prep --help`` is instant)."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import kitti_prep

PACKAGE = Path(kitti_prep.__file__).resolve().parent
PIPELINES = "kitti_prep.pipelines"  # data only (the TOML files), mapped from pipelines/


def _modules() -> dict[str, Path]:
    """``{dotted name: file}`` of every module of the package."""
    names = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def _targets(node: ast.AST, module: str, is_package: bool, known: set[str]) -> list[str]:
    """The package modules an ``import`` / ``from ... import`` node names."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names if alias.name in known]
    base = node.module or ""
    if node.level:  # relative: from the module's package
        anchor = module.split(".") if is_package else module.split(".")[:-1]
        anchor = anchor[: len(anchor) - (node.level - 1)]
        base = ".".join(anchor + ([base] if base else []))
    found = []
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        if sub in known:
            found.append(sub)  # a submodule
        elif base in known:
            found.append(base)  # a name defined in the module
    return found


def import_graph() -> dict[str, set[str]]:
    """Edges ``module -> modules it imports`` (at module level or inside functions), read from
    the source. (The packages' lazy exports name their modules in strings: no edge.)"""
    modules = _modules()
    known = set(modules)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        edges = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                edges.update(_targets(node, name, path.name == "__init__.py", known))
        graph[name] = edges - {name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_import_graph_has_no_circle():
    assert _cycles(import_graph()) == []


def test_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_import_graph_sees_function_level_imports():
    graph = import_graph()
    # imported inside run()
    assert "kitti_prep.build.builder" in graph["kitti_prep.commands.build"]
    assert "kitti_prep.build.executors" in graph["kitti_prep.build.builder"]


_IMPORT_EACH = r"""
import importlib, json, sys
results = {}
for name in json.loads(sys.argv[1]):
    for loaded in [m for m in sys.modules if m == "kitti_prep" or m.startswith("kitti_prep.")]:
        del sys.modules[loaded]
    try:
        importlib.import_module(name)
        results[name] = "ok"
    except ModuleNotFoundError as exc:
        results[name] = "missing " + str(exc.name)
    except Exception as exc:
        results[name] = f"{type(exc).__name__}: {exc}"
print(json.dumps(results))
"""

OPTIONAL = ("torch", "torchvision", "matplotlib", "dask", "distributed", "hdf5plugin")
"""Optional dependencies (extras): a module that needs one that is not installed is skipped."""


def test_every_module_imports_on_its_own():
    names = sorted(n for n in _modules() if n != PIPELINES)
    proc = subprocess.run([sys.executable, "-c", _IMPORT_EACH, json.dumps(names)],
                          capture_output=True, text=True, check=True)
    results = json.loads(proc.stdout.splitlines()[-1])
    failed = {n: r for n, r in results.items()
              if r != "ok" and not (r.startswith("missing ") and r.split()[1].split(".")[0]
                                    in OPTIONAL)}
    assert failed == {}
    assert sum(r == "ok" for r in results.values()) > 0.8 * len(names)


def test_import_kitti_prep_is_light_and_offers_the_entry_points():
    code = ("import sys, kitti_prep\n"
            "heavy = sorted(m for m in ('h5py', 'cv2', 'torch', 'numpy') if m in sys.modules)\n"
            "names = [n for n in ('build', 'ShardDataset', 'load_pipeline') if n in dir(kitti_prep)]\n"
            "print(heavy, names)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[] ['build', 'ShardDataset', 'load_pipeline']"


def test_kitti_prep_entry_points_are_the_library_functions():
    from kitti_prep.shards import ShardDataset
    from kitti_prep.stages.pipeline_config import load_pipeline

    assert (kitti_prep.ShardDataset, kitti_prep.load_pipeline) == (ShardDataset, load_pipeline)


def test_kitti_prep_build_is_the_build_package_callable_as_the_function(monkeypatch):
    import inspect

    import kitti_prep.build.builder as builder
    import kitti_prep.build.tasks as tasks  # the package's modules stay reachable beside the call

    assert kitti_prep.build is sys.modules["kitti_prep.build"]
    assert kitti_prep.build.tasks is tasks and kitti_prep.build.build is builder.build
    assert inspect.signature(kitti_prep.build) == inspect.signature(builder.build)
    calls = []
    monkeypatch.setattr(builder, "build", lambda *a, **k: calls.append((a, k)) or "report")
    from kitti_prep import build

    assert build("flow2015", "root", "out", workers=2) == "report"
    assert calls == [(("flow2015", "root", "out"), {"workers": 2})]


CORE = {"kitti_prep", "kitti_prep.__main__", "kitti_prep.cli", "kitti_prep.errors",
        "kitti_prep.lazy", "kitti_prep.sample"}
"""The package root's own modules; every other concern lives in a subpackage."""


def test_package_root_holds_only_the_core_modules():
    graph = import_graph()
    root = {name for name, path in _modules().items()
            if path.parent == PACKAGE and name != PIPELINES}
    assert root == CORE
    assert {n.split(".")[1] for n in graph if n.count(".") >= 1} >= {"io", "stages", "build",
                                                                      "shards", "train"}


@pytest.mark.parametrize("package", ["kitti_prep.shards", "kitti_prep.io", "kitti_prep.geometry",
                                     "kitti_prep.sample"])
def test_lower_layers_know_nothing_of_the_build(package):
    graph = import_graph()
    upper = ("kitti_prep.build", "kitti_prep.stages", "kitti_prep.commands", "kitti_prep.cli")
    reaches = {f"{name} -> {target}" for name, targets in graph.items()
               if name == package or name.startswith(package + ".")
               for target in targets if target.startswith(upper)}
    assert reaches == set()


@pytest.mark.parametrize("package", ["kitti_prep", "kitti_prep.odometry", "kitti_prep.instances",
                                     "kitti_prep.build", "kitti_prep.stages"])
def test_package_exports_resolve_to_their_modules(package):
    import importlib

    pkg = importlib.import_module(package)
    for name in pkg.__all__:
        module = pkg._EXPORTS.get(name)
        if module is None:  # defined in the package itself
            assert name in vars(pkg)
            continue
        try:
            imported = importlib.import_module(module)
        except ModuleNotFoundError as exc:  # an optional extra (torch)
            assert exc.name.split(".")[0] in OPTIONAL
            continue
        # a name exported as the subpackage of that name is the subpackage (kitti_prep.build)
        value = imported if module == f"{package}.{name}" else getattr(imported, name)
        assert getattr(pkg, name) is value
        assert name in dir(pkg)


def test_package_unknown_attribute_is_an_attribute_error():
    import kitti_prep.odometry

    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        kitti_prep.odometry.nope  # noqa: B018
