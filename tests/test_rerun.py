"""A saved ``config.toml`` reruns its run exactly, and every flag, ``--set`` and study base reaches the run."""

import json
import math
import textwrap
import tomllib

import numpy as np
import pytest

import reconstruct
from optics_sim.cli import main
from optics_sim.config import load_toml
from optics_sim.io import read_exr
from optics_sim.run.config import RunConfig
from optics_sim.study import parse_study, read_parts, run_study
from physics import ParameterError

# Options that differ from each method's defaults; inf budgets stop on iterations, so that
# the methods that train repeat bit for bit whatever the machine's load.
NON_DEFAULT = {
    "nni": {},
    "linear": {},
    "cubic": {},
    "motion": {"block": 8, "window": 2},
    "gaptv": {"iterations": 3, "tv_weight": 0.02, "init": "nni"},
    "inr-paper": {"setting": "experimental", "iterations": 12, "batch_size": 256, "threads": 1},
    "inr": {"time_budget_s": math.inf, "iterations": 15, "batch_size": 512, "lr_final": 1e-4, "threads": 1},
    "inr-physics": {"time_budget_s": math.inf, "iterations": 20, "warm_start": 0.3, "threads": 1, "batch_size": 512},
    "auto": {"candidates": ["nni", "cubic", "motion"], "holdout": 0.2, "seed": 3},
}
SMALL = ["--model", "ideal", "--scene", "moving_disc", "--size", "24x24", "--T", "4", "--noise-sigma", "0.01"]


def _option_flags(options: dict) -> list[str]:
    flags = []
    for key, value in options.items():
        text = "inf" if value == math.inf else json.dumps(value) if isinstance(value, (str, list)) else str(value)
        flags += ["--option", f"{key}={text}"]
    return flags


def _without_timings(value):
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if "seconds" not in k}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _outputs(folder):
    metrics = json.loads((folder / "metrics.json").read_text())
    info = _without_timings(metrics["method_info"])
    channels, _ = read_exr(folder / "reconstruction.exr")
    return metrics["psnr_per_frame"], info, channels, np.load(folder / "measurement.npy")


def test_the_cases_cover_every_method_with_non_default_options():
    assert set(NON_DEFAULT) == set(reconstruct.method_names())
    for method, options in NON_DEFAULT.items():
        defaults = reconstruct.method_options(method)
        assert all(defaults[key] != value for key, value in options.items()), method


@pytest.mark.parametrize("method", sorted(NON_DEFAULT))
def test_saved_config_reruns_bit_identically(tmp_path, method):
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["run", *SMALL, "--method", method, *_option_flags(NON_DEFAULT[method]), "--out", str(first)]) == 0
    saved = load_toml(RunConfig, first / "config.toml")
    assert saved.recon.method == method and saved.recon.options == NON_DEFAULT[method]
    assert main(["run", "--config", str(first / "config.toml"), "--out", str(again)]) == 0
    (psnr_a, info_a, video_a, y_a), (psnr_b, info_b, video_b, y_b) = _outputs(first), _outputs(again)
    assert psnr_a == psnr_b and info_a == info_b
    np.testing.assert_array_equal(y_a, y_b)
    assert video_a.keys() == video_b.keys()
    for name in video_a:
        np.testing.assert_array_equal(video_a[name], video_b[name])


def test_set_overrides_the_saved_method_and_options(tmp_path):
    first = tmp_path / "first"
    assert main(["run", *SMALL, "--method", "gaptv", "--option", "iterations=4", "--out", str(first)]) == 0
    config = str(first / "config.toml")
    assert main(["run", "--config", config, "--set", "recon.options.iterations=2", "--out", str(tmp_path / "b")]) == 0
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["method_info"]["iterations"] == 2
    # Another method starts from its own defaults: gaptv's options do not follow it.
    assert main(["run", "--config", config, "--method", "nni", "--out", str(tmp_path / "c")]) == 0
    assert load_toml(RunConfig, tmp_path / "c" / "config.toml").recon.options == {}
    assert main(["run", *SMALL, "--set", "recon.method=gaptv", "--out", str(tmp_path / "d")]) == 0
    assert load_toml(RunConfig, tmp_path / "d" / "config.toml").recon.method == "gaptv"


def test_unknown_method_options_are_errors_before_running(tmp_path, capsys):
    assert main(["run", *SMALL, "--method", "nni", "--option", "iterations=3", "--out", str(tmp_path / "a")]) == 2
    assert "recon.options.iterations" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    with pytest.raises(ParameterError, match="recon.options.iterationz"):
        load_toml(RunConfig, '[recon]\nmethod = "gaptv"\n[recon.options]\niterationz = 3\n')


STUDY = """
{methods}
[study]
name = "base-options"
[base]
model = "ideal"
scene = {{ name = "moving_disc", rows = 16, cols = 16 }}
mask = {{ T = 4 }}
recon = {{ method = "gaptv", options = {{ iterations = 2, tv_weight = 0.02 }} }}
[axes]
"noise.sigma" = [0.0, 0.01]
"""


METHODS = 'methods = ["gaptv", "nni", { method = "gaptv", options = { iterations = 3 } }]'


@pytest.mark.parametrize("methods", ["", METHODS])
def test_study_base_options_reach_every_point(tmp_path, methods):
    study = parse_study(tomllib.loads(textwrap.dedent(STUDY.format(methods=methods))))
    points = [p for p in study.points() if p.config.recon.method == "gaptv"]
    assert points and all(p.config.recon.options["tv_weight"] == 0.02 for p in points)
    iterations = {p.config.recon.options["iterations"] for p in points}
    assert iterations == ({2} if not methods else {2, 3})
    if not methods:
        run_study(study, tmp_path / "out", workers=1, progress=False)
        rows = read_parts(tmp_path / "out").values()
        assert {r["metrics.method_info.iterations"] for r in rows} == {2}
