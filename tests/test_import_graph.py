"""The package layering as data, checked over every import of the source tree.

The graph holds every ``import`` and ``from ... import`` of the packages, module-level
and function-level alike (found by ``ast``). Two rules:

- an edge between packages is allowed only where ``ALLOWED`` lists it: ``cosim`` ->
  ``fmu_build`` only through the named entry points, ``fmu_build`` -> ``controllers``
  -> ``model``; every other edge between packages fails;
- no module reaches itself through the graph (no import cycle, not even one closed by a
  function-level import).

The runtime carried into pythonfmu FMUs (``fmu_build.assemble.RUNTIME_MODULES``) imports
only the standard library and the carried modules.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("model", "controllers", "fmu_build", "cosim")

#: importing package -> {imported package: the modules it may import there, or "*" for any}
ALLOWED = {
    "model": {},
    "controllers": {"model": "*"},
    "fmu_build": {"controllers": "*", "model": "*"},
    "cosim": {
        # built-in FMUs by name, their names and backends
        "fmu_build": {"fmu_build.builtin", "fmu_build.catalog",
                      # the C compiler of the stepping kernel (cosim/kernel)
                      "fmu_build.native", "fmu_build.native.builder", "fmu_build.native.toolchain"},
        # the validation layer of the TOML files, transfer functions in files, the sampler,
        # the command-line parser
        "model": {"model.validation", "model.tf_forms", "model.sampling", "model.cli"},
    },
}

#: cosim modules that may import the native toolchain (the kernel compiles its C loop)
NATIVE_TOOLCHAIN_USERS = {"cosim.kernel"}


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``PACKAGES``."""
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def imported(module: str, path: Path, known) -> set[str]:
    """The project modules ``module`` imports anywhere in its file (nearest known module)."""
    base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                prefix = ".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                prefix = node.module
            names = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in known else prefix for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] not in PACKAGES:
                continue
            while name not in known and "." in name:
                name = name.rsplit(".", 1)[0]
            if name != module:
                found.add(name)
    return found


def graph() -> dict[str, set[str]]:
    files = module_files()
    return {m: imported(m, f, files) for m, f in files.items()}


def _ancestor(a: str, b: str) -> bool:
    return b == a or a.startswith(b + ".")


def layering_violations(edges: dict[str, set[str]]) -> list[str]:
    bad = []
    for src, targets in sorted(edges.items()):
        sp = src.split(".")[0]
        for dst in sorted(targets):
            dp = dst.split(".")[0]
            if dp == sp:
                continue
            allowed = ALLOWED[sp].get(dp)
            if allowed is None or (allowed != "*" and dst not in allowed):
                bad.append(f"{src} -> {dst}")
            elif dst.startswith("fmu_build.native") and not any(_ancestor(src, u) for u in NATIVE_TOOLCHAIN_USERS):
                bad.append(f"{src} -> {dst} (only {', '.join(sorted(NATIVE_TOOLCHAIN_USERS))} uses the toolchain)")
    return bad


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (scipy's csgraph); an edge
    from a module to a package that contains it is left out (importing a module imports
    its packages first anyway)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nodes = sorted(set(edges).union(*edges.values()))
    at = {n: i for i, n in enumerate(nodes)}
    pairs = [(at[s], at[d]) for s, ds in edges.items() for d in ds if not s.startswith(d + ".")]
    rows, cols = zip(*pairs) if pairs else ((), ())
    adjacency = coo_matrix(([1] * len(pairs), (rows, cols)), shape=(len(nodes), len(nodes)))
    _, label = connected_components(adjacency, directed=True, connection="strong")
    groups: dict[int, list[str]] = {}
    for n, g in zip(nodes, label):
        groups.setdefault(int(g), []).append(n)
    return sorted(g for g in groups.values() if len(g) > 1)


def test_the_packages_depend_only_along_the_allowed_edges():
    assert layering_violations(graph()) == []


def test_no_import_cycle_not_even_through_function_level_imports():
    assert cycles(graph()) == []


def test_the_checks_find_a_seeded_back_edge_and_cycle():
    edges = graph()
    edges["model.plant"] = edges["model.plant"] | {"cosim.scenario"}
    assert "model.plant -> cosim.scenario" in layering_violations(edges)
    edges["fmu_build.catalog"] = edges["fmu_build.catalog"] | {"fmu_build.builtin"}
    assert any({"fmu_build.builtin", "fmu_build.catalog"} <= set(c) for c in cycles(edges))


def test_the_carried_runtime_imports_the_standard_library_and_itself_only():
    from fmu_build import assemble

    carried = set(assemble.RUNTIME_MODULES)
    bad = []
    for module, (_, src) in sorted(assemble.RUNTIME_MODULES.items()):
        for node in ast.walk(ast.parse(src.read_text(), str(src))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] if not node.level else []
                if node.level:
                    pkg = module.rsplit(".", node.level)[0]
                    names = [f"{pkg}.{node.module}" if node.module else pkg]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top == "__future__" or name in carried:
                    continue
                if top == "pythonfmu":  # the FMU's own binding, present wherever it runs
                    continue
                bad.append(f"{module} imports {name}")
    assert bad == []


def test_the_runtime_does_not_carry_the_xml_writer():
    from fmu_build import assemble

    assert "fmu_build.model_description" not in assemble.RUNTIME_MODULES


@pytest.mark.parametrize("module", ["fmu_build.builtin", "cosim.ssp"])
def test_named_modules_are_in_the_graph(module):
    assert module in graph()
