"""The layering rules, checked on the source (every import, at module level or inside a function).

physics <- scenes, reconstruct <- optics_sim; inside optics_sim the physical models
(optics, render, sensor, bench) never import the runs, the studies or the solvers; no
module imports form a cycle.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("physics", "scenes", "reconstruct", "optics_sim")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


MODULES = {_module_name(p): p for package in PACKAGES for p in _files(package)}


def _imports(path: Path) -> set[str]:
    """The modules ``path`` imports, relative imports resolved; ``from a import b`` is ``a.b`` when that is a module."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            for alias in node.names:
                full = f"{module}.{alias.name}"
                out.add(full if full in MODULES else module)
    return out


def _top(names: set[str]) -> set[str]:
    return {n.split(".")[0] for n in names}


def _ids(paths):
    return [str(p.relative_to(ROOT)) for p in paths]


@pytest.mark.parametrize("path", _files("physics"), ids=_ids(_files("physics")))
def test_physics_imports_nothing_of_ours(path):
    assert not _top(_imports(path)) & {"scenes", "reconstruct", "optics_sim"}


@pytest.mark.parametrize("path", _files("scenes"), ids=_ids(_files("scenes")))
def test_scenes_import_physics_only(path):
    assert not _top(_imports(path)) & {"reconstruct", "optics_sim"}


@pytest.mark.parametrize("path", _files("reconstruct"), ids=_ids(_files("reconstruct")))
def test_reconstruct_imports_physics_only(path):
    assert not _top(_imports(path)) & {"scenes", "optics_sim", "mitsuba", "drjit"}


MODELS = [p for sub in ("optics", "render", "sensor", "bench") for p in _files(f"optics_sim/{sub}")]


@pytest.mark.parametrize("path", MODELS, ids=_ids(MODELS))
def test_the_physical_models_never_import_runs_studies_or_solvers(path):
    imported = _imports(path)
    assert not {n for n in imported if n.startswith(("optics_sim.run", "optics_sim.study", "optics_sim.cli"))}
    assert not _top(imported) & {"reconstruct", "scenes"}


def test_no_import_cycles():
    graph = {name: {m for m in _imports(path) if m in MODULES and m != name} for name, path in MODULES.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(node, trail):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(trail[trail.index(nxt):] + [nxt] if nxt in trail else [node, nxt])
            elif nxt not in state:
                visit(nxt, [*trail, nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert not cycles, " | ".join(" -> ".join(c) for c in cycles)


def test_the_rules_see_the_imports():
    """The checks above must not pass because they parse nothing."""
    assert "physics.operator" in _imports(ROOT / "physics" / "streak.py")
    assert "optics_sim.render.engine" in _imports(ROOT / "optics_sim" / "bench" / "camera.py")
    assert "reconstruct" in _top(_imports(ROOT / "optics_sim" / "run" / "pipeline.py"))
