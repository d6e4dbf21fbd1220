"""The layering rule, checked on the source: scenes <- optics_sim <- reconstruct."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMPOSERS = {"optics_sim/pipeline.py", "optics_sim/cli.py", "optics_sim/study.py", "optics_sim/study_plots.py"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _files(package: str):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", _files("scenes"), ids=lambda p: str(p.relative_to(ROOT)))
def test_scenes_imports_nothing_of_ours(path):
    assert not _imports(path) & {"optics_sim", "reconstruct"}


@pytest.mark.parametrize("path", _files("reconstruct"), ids=lambda p: str(p.relative_to(ROOT)))
def test_reconstruct_never_imports_the_renderer(path):
    assert not _imports(path) & {"mitsuba", "drjit"}
    text = path.read_text()
    assert "optics_sim.render" not in text and "optics_sim.optics" not in text


@pytest.mark.parametrize("path", _files("optics_sim"), ids=lambda p: str(p.relative_to(ROOT)))
def test_only_the_pipeline_composes_the_layers(path):
    rel = str(path.relative_to(ROOT))
    if rel not in COMPOSERS:
        assert "reconstruct" not in _imports(path)
