import json

import numpy as np
import pytest

import scenes
from optics_sim.cli import main
from optics_sim.io import read_exr
from optics_sim.provenance import code_fingerprint


def test_mask_command_writes_description(tmp_path):
    assert main(["mask", "--T", "16", "--size", "64x80", "--lattice", "diamond", "--out", str(tmp_path)]) == 0
    info = json.loads((tmp_path / "mask.json").read_text())
    for key in ("T", "kind", "lattice", "alpha", "beta", "min_sq_distance", "density", "transmittance"):
        assert key in info
    assert info["min_sq_distance"] == 6.0
    assert np.load(tmp_path / "mask.npy").shape == (64, 80)
    assert (tmp_path / "coverage.png").stat().st_size > 0


def test_run_then_reconstruct_round_trip(tmp_path):
    run_dir, rec_dir = tmp_path / "run", tmp_path / "rec"
    assert (
        main(
            ["run", "--model", "ideal", "--scene", "moving_disc", "--T", "8", "--size", "48x40", "--out", str(run_dir)]
        )
        == 0
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert {"psnr_db", "ssim", "psnr_per_frame", "seconds"} <= set(metrics)
    assert len(metrics["psnr_per_frame"]) == 8
    assert metrics["versions"]["code"] == code_fingerprint() and metrics["scene_files"] == {}
    for name in (
        "config.toml",
        "measurement.exr",
        "measurement.png",
        "reconstruction.exr",
        "reconstruction.gif",
        "comparison.png",
    ):
        assert (run_dir / name).stat().st_size > 0
    channels, header = read_exr(run_dir / "reconstruction.exr")
    assert len(channels) == 8 and header["T"] == 8
    assert (
        main(
            [
                "reconstruct",
                str(run_dir / "measurement.exr"),
                "--mask",
                str(run_dir / "mask.npy"),
                "--out",
                str(rec_dir),
            ]
        )
        == 0
    )
    again, _ = read_exr(rec_dir / "reconstruction.exr")
    np.testing.assert_allclose(again["frame003"], channels["frame003"], atol=1e-6)
    # What reproduces it: the method's options, every input by path and content.
    saved = json.loads((rec_dir / "metrics.json").read_text())
    assert saved["recon"] == {"method": "nni", "options": {}, "holdout": 0.0}
    assert saved["versions"]["code"] == code_fingerprint()
    assert saved["inputs"]["mask"]["path"] == str((run_dir / "mask.npy").resolve())
    assert saved["inputs"]["measurement"]["sha256"] == scenes.content_fingerprint(run_dir / "measurement.exr")
    # Rerunning from the saved configuration reproduces the metrics.
    assert main(["run", "--config", str(run_dir / "config.toml"), "--out", str(tmp_path / "again")]) == 0
    assert json.loads((tmp_path / "again" / "metrics.json").read_text())["psnr_db"] == metrics["psnr_db"]


def test_a_run_records_the_content_of_the_video_it_read(tmp_path):
    """Its configuration names the file, whose content can change under the name."""
    import hashlib

    video = tmp_path / "clip.npy"
    np.save(video, np.random.default_rng(0).random((4, 16, 16), dtype=np.float32))
    run_dir = tmp_path / "run"
    assert main(["run", "--model", "ideal", "--scene", str(video), "--T", "4", "--out", str(run_dir)]) == 0
    files = json.loads((run_dir / "metrics.json").read_text())["scene_files"]
    assert files == {str(video.resolve()): hashlib.sha256(video.read_bytes()).hexdigest()}


def test_cli_errors_name_the_parameter(tmp_path, capsys):
    assert main(["run", "--T", "1", "--out", str(tmp_path)]) == 2
    assert "mask.T" in capsys.readouterr().err
    assert main(["run", "--size", "12xA", "--out", str(tmp_path)]) == 2
    assert "--size" in capsys.readouterr().err
    assert main(["reconstruct", str(tmp_path / "none.exr"), "--mask", "m.npy", "--out", str(tmp_path)]) == 2
    assert "measurement" in capsys.readouterr().err
    assert not list(tmp_path.glob("**/*.part*"))


def test_reconstruct_checks_T(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert (
        main(["run", "--model", "ideal", "--scene", "bars", "--T", "4", "--size", "16x16", "--out", str(run_dir)]) == 0
    )
    code = main(
        [
            "reconstruct",
            str(run_dir / "measurement.npy"),
            "--mask",
            str(run_dir / "mask.npy"),
            "--T",
            "7",
            "--out",
            str(tmp_path / "rec"),
        ]
    )
    assert code == 2
    assert "T=7" in capsys.readouterr().err


def test_camera_preset_sets_the_sensor_and_set_overrides_it():
    from optics_sim.cli import _run_config, build_parser

    args = build_parser().parse_args(["run", "--camera", "cmv4000-colour", "--set", "sensor.read_noise_e=5"])
    config = _run_config(args)
    assert config.sensor.cfa == "GBRG" and config.sensor.read_noise_e == 5
    assert _run_config(build_parser().parse_args(["run"])).sensor.cfa == "none"


def test_the_parser_loads_no_heavy_library():
    """--help and argument errors answer at once: building the parser imports neither torch,
    the renderer nor scipy (scipy.stats alone took a second)."""
    import subprocess
    import sys

    code = ("import sys; from optics_sim.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('torch', 'scipy', 'mitsuba', 'drjit', 'skimage') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_the_calibrate_help_names_every_distortion_model(capsys):
    """The parser cannot import the calibration (it loads the renderer), so its help lists the models by hand."""
    from optics_sim.bench.calibration import DISTORTION_MODELS
    from optics_sim.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["calibrate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    listed = text.split("distortion model: ")[1].split(" (default")[0]
    assert listed.replace(" or ", ", ").split(", ") == [*DISTORTION_MODELS, "auto"]


def test_the_lens_report_takes_the_run_flags():
    from optics_sim.cli import _run_config, build_parser
    from optics_sim.optics.dmd import dmd_preset

    args = build_parser().parse_args(["optics", "--set", "bench.defocus_um=50", "--dmd", "dlp4500", "--size", "64x48",
                                      "--out", "unused"])
    config = _run_config(args)
    assert config.bench.defocus_um == 50 and config.bench.dmd == dmd_preset("dlp4500")
    assert (config.scene.rows, config.scene.cols) == (64, 48)


def test_another_scene_starts_from_its_own_options(tmp_path):
    from optics_sim.cli import _run_config, build_parser
    from optics_sim.config import dump_toml

    args = build_parser().parse_args(["run", "--scene", "photo", "--set", "scene.options.motion=rotate"])
    saved = tmp_path / "config.toml"
    saved.write_text(dump_toml(_run_config(args)))
    same = _run_config(build_parser().parse_args(["run", "--config", str(saved), "--scene", "photo"]))
    assert same.scene.options == {"motion": "rotate"}
    other = _run_config(build_parser().parse_args(["run", "--config", str(saved), "--scene", "fan"]))
    assert other.scene.name == "fan" and other.scene.options == {}


def test_a_video_path_is_saved_so_that_the_configuration_reruns_from_any_folder(tmp_path, monkeypatch):
    """config.toml held the path as typed: rerun from another folder, the video was not found."""
    from optics_sim.cli import _run_config, build_parser
    from optics_sim.config import dump_toml

    (tmp_path / "data").mkdir()
    np.save(tmp_path / "data" / "v.npy", np.zeros((4, 16, 16), np.float32))
    monkeypatch.chdir(tmp_path)
    config = _run_config(build_parser().parse_args(["run", "--scene", "data/v.npy"]))
    assert config.scene.name == str(tmp_path / "data" / "v.npy")
    # a saved configuration whose path is relative to its own folder
    (tmp_path / "runs").mkdir()
    saved = tmp_path / "runs" / "config.toml"
    saved.write_text(dump_toml(config).replace(str(tmp_path / "data" / "v.npy"), "../data/v.npy"))
    monkeypatch.chdir(tmp_path / "data")
    assert _run_config(build_parser().parse_args(["run", "--config", str(saved)])).scene.name == config.scene.name
    assert _run_config(build_parser().parse_args(["run", "--scene", "cacti:drop40"])).scene.name == "cacti:drop40"


def test_a_constant_scene_is_noted_and_its_metrics_stay_strict_json(tmp_path, capsys):
    np.save(tmp_path / "blank.npy", np.zeros((4, 24, 24), np.float32))
    out = tmp_path / "run"
    assert main(["run", "--model", "ideal", "--scene", str(tmp_path / "blank.npy"), "--T", "4", "--size", "24x24",
                 "--method", "nni", "--out", str(out)]) == 0
    assert "so its scores measure nothing" in capsys.readouterr().out
    json.loads((out / "metrics.json").read_text(), parse_constant=lambda name: pytest.fail(f"{name} in metrics.json"))


def test_the_versions_name_the_checkouts_commit():
    """A code fingerprint alone could not be traced back to a commit."""
    import subprocess
    from pathlib import Path

    from optics_sim.provenance import _versions, git_commit, software_versions

    _versions.cache_clear()  # read once per process: a commit since would not show

    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert git_commit().split("+")[0] == head.stdout.strip() == software_versions()["git"].split("+")[0]


def test_json_outputs_are_strict_with_non_finite_numbers_as_null(tmp_path):
    """A diverged candidate's inf held-out error (or a NaN) was written as bare Infinity / NaN."""
    from optics_sim.io import write_json

    write_json(tmp_path / "m.json", {"a": float("inf"), "b": [np.float32("nan"), 1.0], "c": np.array([np.inf, 2])})
    text = (tmp_path / "m.json").read_text()
    assert json.loads(text, parse_constant=lambda name: pytest.fail(name)) == {"a": None, "b": [None, 1.0],
                                                                               "c": [None, 2.0]}


def test_seed_sets_every_draw_of_a_run():
    """On the bench the render's Monte-Carlo noise is most of a shot's: --seed kept render.seed at 0."""
    from optics_sim.cli import _run_config, build_parser

    bench = _run_config(build_parser().parse_args(["run", "--seed", "3"]))
    assert (bench.seed, bench.mask.seed, bench.render.seed) == (3, 3, 3)
    ideal = _run_config(build_parser().parse_args(["run", "--model", "ideal", "--seed", "3"]))
    assert (ideal.seed, ideal.mask.seed, ideal.render.seed) == (3, 3, 0)


def test_a_setting_the_run_does_not_use_is_said(tmp_path, capsys):
    """render.spp with the forward engine ran and said nothing (a study refuses such an axis)."""
    out = tmp_path / "run"
    assert main(["run", "--model", "ideal", "--scene", "moving_disc", "--T", "4", "--size", "24x24", "--method", "nni",
                 "--seed", "3", "--out", str(out)]) == 0
    assert "seed = 3 is not used: the ideal model without noise draws nothing" in capsys.readouterr().out


def test_the_loaders_warnings_and_an_hwt_array_are_in_the_runs_log(tmp_path):
    """The dark-video warning went to stderr only, beside a study's progress bar, and not into its rows."""
    from optics_sim.config import replace_dotted
    from optics_sim.run.config import RunConfig
    from optics_sim.run.pipeline import run

    np.save(tmp_path / "u12.npy", (np.arange(16 * 16 * 16).reshape(16, 16, 16) % 4096).astype(np.uint16)[:, :, :8])
    config = replace_dotted(RunConfig(model="ideal"), "scene.name", str(tmp_path / "u12.npy"))
    for key, value in {"scene.rows": 16, "scene.cols": 16, "mask.T": 4, "recon.method": "nni"}.items():
        config = replace_dotted(config, key, value)
    logs = []
    run(config, log=logs.append)
    assert any("a dark video" in line and "white_level" in line for line in logs)
    assert any("last axis is the shortest" in line for line in logs)
    np.save(tmp_path / "hwt.npy", np.random.default_rng(0).random((20, 33, 5), dtype=np.float32))
    logs = []
    run(replace_dotted(config, "scene.name", str(tmp_path / "hwt.npy")), log=logs.append)
    assert any("last axis is the shortest" in line for line in logs)


def test_an_image_file_of_the_photo_scene_is_saved_absolute(tmp_path, monkeypatch):
    import imageio.v3 as iio

    from optics_sim.cli import _run_config, build_parser

    iio.imwrite(tmp_path / "img.png", np.zeros((20, 20), np.uint8))
    monkeypatch.chdir(tmp_path)
    config = _run_config(build_parser().parse_args(["run", "--scene", "photo", "--set", "scene.options.image=img.png"]))
    assert config.scene.options["image"] == str(tmp_path / "img.png")
