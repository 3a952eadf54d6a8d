"""The import rules of the package layout, checked from the source: no module imports another module's private
names; calibration, data and panorama import nothing from benchmarks; data imports nothing from the other
packages."""
import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("data", "estimators", "calibration", "panorama", "benchmarks")
FORBIDDEN = {"data": {"estimators", "calibration", "panorama", "benchmarks"},
             "calibration": {"benchmarks"}, "panorama": {"benchmarks"}}


def _imports(path: Path):
    """(line, imported package or None, module path, imported names) of every import in a source file."""
    pkg = path.parent.name
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:  # relative: inside the same package
                mod = f"orientrack.{pkg}" + (f".{node.module}" if node.module else "")
            else:
                mod = node.module or ""
            yield node.lineno, mod, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, []


def _target(mod: str):
    parts = mod.split(".")
    return parts[1] if parts[0] == "orientrack" and len(parts) > 1 else None


def test_import_rules():
    bad = []
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).glob("*.py")):
            for line, mod, names in _imports(path):
                where = f"{pkg}/{path.name}:{line}"
                target = _target(mod)
                if target in FORBIDDEN.get(pkg, ()):
                    bad.append(f"{where} imports {mod} ({pkg} must not import {target})")
                if _target(mod):
                    for n in names:
                        if n.startswith("_"):
                            bad.append(f"{where} imports the private name {n} from {mod}")
    assert not bad, "\n".join(bad)


def test_the_rules_catch_a_violation(tmp_path):
    """The checker itself: a private import and an upward import are both found."""
    d = tmp_path / "data"
    d.mkdir()
    (d / "x.py").write_text("from orientrack.benchmarks.cli import _Parser\n")
    found = list(_imports(d / "x.py"))
    assert found == [(1, "orientrack.benchmarks.cli", ["_Parser"])]
    assert _target(found[0][1]) in FORBIDDEN["data"] and found[0][2][0].startswith("_")


def _modules() -> dict:
    """{module name: path} of every source module of the package, sub-packages included."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).with_suffix("").parts
            if "tests" in rel:
                continue
            name = ".".join(("orientrack",) + (rel[:-1] if rel[-1] == "__init__" else rel))
            out[name] = path
    return out


def _edges(name: str, path: Path, known: dict) -> set:
    """The project modules that module ``name`` imports, at its top or inside a function."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            mod = (f"{base}.{node.module}" if node.module else base) if node.level else node.module or ""
            for a in node.names:
                if f"{mod}.{a.name}" in known:
                    found.add(f"{mod}.{a.name}")
                elif mod in known:
                    found.add(mod)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in known}
    found.discard(name)
    return found


def _cycles(graph: dict) -> list:
    """Every import cycle (a list of modules, first repeated last) found by depth-first search."""
    out, state = [], {}

    def visit(m, stack):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                out.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack)
        stack.pop()
        state[m] = 2
    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    return out


def _package_modules(graph: dict) -> dict:
    """The graph without the package __init__ modules' own edges (a package imports its modules lazily)."""
    return {m: {n for n in e if not _is_package(n)} for m, e in graph.items() if not _is_package(m)}


def _is_package(name: str) -> bool:
    return (REPO / Path(*name.split(".")[1:]) / "__init__.py").is_file()


def test_no_import_cycle():
    known = _modules()
    graph = _package_modules({m: _edges(m, p, known) for m, p in known.items()})
    cycles = _cycles(graph)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_the_cycle_finder_finds_one():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_study_is_imported_outside_the_studies():
    known = _modules()
    studies = "orientrack.benchmarks.studies"
    bad = [f"{m} imports {n}" for m, p in known.items() if not m.startswith(studies)
           for n in _edges(m, p, known) if n.startswith(studies)]
    assert not bad, "\n".join(bad)


def test_no_source_file_over_600_lines():
    long = [f"{p.relative_to(REPO)}: {n} lines" for p in _modules().values()
            if (n := len(p.read_text().splitlines())) > 600]
    assert not long, "\n".join(long)
