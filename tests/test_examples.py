"""The examples run, on small sizes."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quickstart(tmp_path):
    results = _load("quickstart").main(["--size", "48", "--T", "8", "--out", str(tmp_path / "q.png")])
    assert (tmp_path / "q.png").stat().st_size > 0
    assert results["gaptv"] > results["nni"] > 10


def test_bench_shot():
    pytest.importorskip("mitsuba")
    results = _load("bench_shot").main(["--size", "24", "--T", "4"])
    assert all(v > 8 for v in results.values())


def test_study(tmp_path):
    summary = _load("study").main(["--out", str(tmp_path / "s"), "--size", "24"])
    assert summary["ok"] == summary["points"] == 8
    assert list((tmp_path / "s" / "plots").glob("*.png"))


def test_lab_path(tmp_path):
    pytest.importorskip("mitsuba")
    results = _load("lab_path").main(["--size", "32", "--T", "4", "--out", str(tmp_path / "lab")])
    for from_lab, simulated in results.values():
        assert from_lab == pytest.approx(simulated, abs=0.2)
