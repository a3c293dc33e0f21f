"""No import cycles among the project's packages, and no runtime package that imports the evaluation.

The graph is grimp's (``grimp.build_graph``): one edge per module that an import statement names,
wherever the statement is (module level, inside a function, under ``if TYPE_CHECKING:``). A direct
import A -> B closes a cycle exactly when a chain of imports leads from B back to A.
"""

from __future__ import annotations

import pathlib

import grimp
import pytest

PACKAGES = ("schemas", "services", "recorder", "models", "bench", "training")
RUNTIME = ("schemas", "services", "recorder", "models")
"""What the services run: none of it may import the benchmarks, their data generators or training."""
EVALUATION = ("bench", "training")


def import_cycles(*packages: str) -> list[tuple[str, ...]]:
    """Every import cycle among the modules of ``packages``, each once, as (A, B, ..., A)."""
    graph = grimp.build_graph(*packages, exclude_type_checking_imports=False, cache_dir=None)
    seen: set[frozenset[str]] = set()
    cycles: list[tuple[str, ...]] = []
    for importer in sorted(graph.modules):
        for imported in sorted(graph.find_modules_directly_imported_by(importer)):
            back = graph.find_shortest_chain(imported, importer)
            if back is None:
                continue
            members = frozenset(back)
            if members not in seen:
                seen.add(members)
                cycles.append((importer, *back))
    return cycles


def test_the_packages_import_each_other_without_cycles() -> None:
    cycles = import_cycles(*PACKAGES)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def runtime_imports_of_evaluation(graph: grimp.ImportGraph, runtime: tuple[str, ...],
                                  evaluation: tuple[str, ...]) -> list[tuple[str, ...]]:
    """Every chain of imports from a module of ``runtime`` to one of ``evaluation`` (one per pair of packages)."""
    chains: list[tuple[str, ...]] = []
    for r in runtime:
        for e in evaluation:
            chain = graph.find_shortest_chains(r, e, as_packages=True)
            chains += sorted(chain)
    return chains


def test_no_runtime_module_imports_the_evaluation_data_or_training() -> None:
    graph = grimp.build_graph(*PACKAGES, exclude_type_checking_imports=False, cache_dir=None)
    chains = runtime_imports_of_evaluation(graph, RUNTIME, EVALUATION)
    assert not chains, "runtime modules that import bench/ or training/:\n" + "\n".join(" -> ".join(c) for c in chains)


def test_a_runtime_import_of_the_evaluation_is_found(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for pkg, files in {"rt_pkg": {"core.py": "def f() -> None:\n    from rt_pkg import helper\n",
                                  "helper.py": "import ev_pkg.data\n"},
                       "ev_pkg": {"data.py": "import rt_pkg.core\n"}}.items():
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
        for name, text in files.items():
            (tmp_path / pkg / name).write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    graph = grimp.build_graph("rt_pkg", "ev_pkg", cache_dir=None)
    assert runtime_imports_of_evaluation(graph, ("rt_pkg",), ("ev_pkg",)) == [("rt_pkg.helper", "ev_pkg.data")]
    assert runtime_imports_of_evaluation(graph, ("ev_pkg",), ("rt_pkg",)) == [("ev_pkg.data", "rt_pkg.core")]


def test_a_cycle_through_a_function_or_type_checking_import_is_found(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pkg = tmp_path / "cyclic_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f() -> None:\n    from cyclic_pkg import b\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    from cyclic_pkg.a import f\n")
    (pkg / "c.py").write_text("import cyclic_pkg.a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert import_cycles("cyclic_pkg") == [("cyclic_pkg.a", "cyclic_pkg.b", "cyclic_pkg.a")]
