"""A lab's mask frame: the calibrated operator's own error, measured from lab files, in the damping."""

import dataclasses
import json
import shutil

import numpy as np
import pytest

import reconstruct
from optics_sim import io
from optics_sim.bench.calibration import load_calibration, save_calibration
from optics_sim.coded_aperture import load_mask, mask_identity
from optics_sim.config import replace_dotted
from optics_sim.lab.calibrate import calibrate_lab, lab_measurement
from optics_sim.lab.manifest import read_manifest, write_manifest
from optics_sim.run.commands import calibrate_command, reconstruct_command
from optics_sim.run.config import ReconConfig, RunConfig
from optics_sim.run.pipeline import load_scene_video, run
from physics._validate import ParameterError


@pytest.fixture(scope="module")
def matched(tmp_path_factory):
    """A 64 x 64, T = 8 run with the physical photon noise (which measures its operator's
    error), its lab export with a mask frame, the lab calibration and reconstruction."""
    root = tmp_path_factory.mktemp("matched")
    config = RunConfig()
    settings = {"scene.rows": 64, "scene.cols": 64, "mask.T": 8, "camera.render_noise": "match",
                "camera.max_render_passes": 8}
    for key, value in settings.items():
        config = replace_dotted(config, key, value)
    metrics = run(config, root / "run", export_lab=root / "lab", log=lambda *_: None)
    summary = calibrate_command(root / "lab", root / "cal", log=lambda *_: None)
    rec = reconstruct_command(root / "lab" / "streak.png", root / "lab" / "patterns" / "mask.png", root / "rec",
                              calibration=root / "cal" / "calibration.npz",
                              recon=ReconConfig(config.recon.method, {}), log=lambda *_: None)
    return {"root": root, "config": config, "metrics": metrics, "summary": summary, "rec": rec}


def test_the_lab_measures_the_operators_error_from_its_mask_frame(matched):
    root = matched["root"]
    run_error = matched["metrics"]["calibration"]["model_error"]
    assert 0.003 < run_error < 0.05
    mask = load_mask(root / "lab" / "patterns" / "mask.png")
    frames = read_manifest(root / "lab").mask_frames
    assert len(frames) == 1 and frames[0].mask_sha256 == mask_identity(mask)
    cal = load_calibration(root / "cal" / "calibration.npz")
    lab_error = cal.model_errors[mask_identity(mask)]
    # The export's frame keeps the render's Monte-Carlo noise (8 passes), which the run
    # subtracted and a lab cannot: the lab's estimate is that much higher, not lower.
    assert run_error < lab_error["median_psf"] < 2 * run_error
    assert lab_error["field_psf"] == pytest.approx(lab_error["median_psf"], rel=0.2)
    assert matched["summary"]["model_errors"] == cal.model_errors
    # The lab operator carries it into the damping; another mask gets none.
    assert cal.operator(mask).model_error == lab_error["median_psf"]
    assert cal.operator(mask, field_psf=True).model_error == lab_error["field_psf"]
    assert cal.operator(1 - mask).model_error == 0.0
    assert cal.operator(mask, model_error=0.01).model_error == 0.01
    metrics = json.loads((root / "rec" / "metrics.json").read_text())
    assert metrics["model_error"] == lab_error["median_psf"]


def _nni_psnr(video, y, operator):
    return reconstruct.video_metrics(video, reconstruct.reconstruct(y, operator, "nni").video)["psnr_db"]


def test_the_lab_reconstruction_is_the_runs_at_the_measured_error(matched):
    """From the lab files, NNI (the run's method) is what the run's own measurement gives
    through the run's calibration at the lab's measured error, and the error reaches the
    damping: without it the video differs (which way is not the test's: see below)."""
    root, config = matched["root"], matched["config"]
    assert config.recon.method == "nni"
    video = load_scene_video(config.scene, config.mask.T)
    channels, _ = io.read_exr(root / "rec" / "reconstruction.exr")
    lab_psnr = reconstruct.video_metrics(video, np.stack([channels[k] for k in sorted(channels)]))["psnr_db"]
    mask = load_mask(root / "lab" / "patterns" / "mask.png")
    lab = load_calibration(root / "cal" / "calibration.npz")
    error = lab.model_errors[mask_identity(mask)]["median_psf"]
    simulated = load_calibration(root / "run" / "calibration.npz").operator(mask, model_error=error)
    assert lab_psnr == pytest.approx(_nni_psnr(video, np.load(root / "run" / "measurement.npy"), simulated), abs=0.25)
    y = lab_measurement(root / "lab" / "streak.png", lab)
    # The error raises the damping: +0.66 dB here before the expansion damped the changes
    # between frames; since then 20.81 dB with it against 20.98 without (2026-12-18).
    assert abs(lab_psnr - _nni_psnr(video, y, lab.operator(mask, model_error=0.0))) > 0.05


def test_mask_frames_that_contradict_the_files_are_refused_by_name(matched, tmp_path):
    folder = tmp_path / "lab"
    shutil.copytree(matched["root"] / "lab", folder)
    manifest = read_manifest(folder)
    frame = manifest.mask_frames[0]
    # a power 2x off passed as a 39 % error of the operator, which the damping then took
    for change, name in (({"mask_sha256": "0" * 64}, "mask_frames.mask_sha256"), ({"T": 6}, "mask_frames.T"),
                         ({"led_relative_power": 2 * frame.led_relative_power}, "mask_frames.led_relative_power")):
        write_manifest(folder, dataclasses.replace(manifest, mask_frames=(dataclasses.replace(frame, **change),)))
        with pytest.raises(ParameterError, match=name):
            calibrate_lab(folder)
    import imageio.v3 as iio

    stack = iio.imread(folder / frame.files[0], index=None, plugin="tifffile")
    iio.imwrite(folder / "one.png", stack[0])
    write_manifest(folder, dataclasses.replace(manifest, mask_frames=(dataclasses.replace(frame, files=("one.png",)),)))
    with pytest.raises(ParameterError, match="at least two raw frames"):
        calibrate_lab(folder)
    toml = (folder / "lab.toml").read_text()
    start = toml.index("[[mask_frames]]")
    (folder / "lab.toml").write_text(toml[:start] + "\n".join(line for line in toml[start:].splitlines()
                                                              if not line.startswith("led_relative_power")))
    with pytest.raises(ParameterError, match=r"mask_frames\.led_relative_power.*required"):
        read_manifest(folder)


def test_calibration_files_keep_the_model_errors_and_version_2_files_still_read(matched, tmp_path):
    path = save_calibration(tmp_path / "c.npz", load_calibration(matched["root"] / "cal" / "calibration.npz"))
    assert load_calibration(path).model_errors == matched["summary"]["model_errors"]
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta["file_version"] = 2
    del meta["model_errors"]
    np.savez_compressed(tmp_path / "v2.npz", meta=json.dumps(meta), **arrays)
    assert load_calibration(tmp_path / "v2.npz").model_errors is None
    meta["file_version"] = 1
    np.savez_compressed(tmp_path / "v1.npz", meta=json.dumps(meta), **arrays)
    with pytest.raises(ParameterError, match="versions 2, 3"):
        load_calibration(tmp_path / "v1.npz")


def test_the_report_maps_the_mask_frames_residual(matched):
    import imageio.v3 as iio

    from optics_sim.lab.report import calibration_report

    root = matched["root"]
    cal = load_calibration(root / "cal" / "calibration.npz")
    _, arrays = calibration_report(root / "lab", cal)
    residual = arrays["mask_frame_residual"]
    assert residual.shape == tuple(cal.sensor_shape)
    lit = np.isfinite(residual)
    assert 0.2 < lit.mean() < 1 and np.all(np.abs(residual[lit]) < 0.5) and np.std(residual[lit]) > 0
    assert arrays["mask_frame_error"] == cal.model_errors[read_manifest(root / "lab").mask_frames[0].mask_sha256][
        "median_psf"]
    # A third column of panels: the figure is half as wide again as without a mask frame.
    assert iio.imread(root / "cal" / "calibration_report.png").shape[1] == 1500


def test_a_matched_runs_calibration_keeps_the_error_it_measured(matched, tmp_path):
    """Reconstructed again from the run's own files, the shot gets the run's damping: the same video."""
    root = matched["root"] / "run"
    cal = load_calibration(root / "calibration.npz")
    mask = np.load(root / "mask.npy")
    error = matched["metrics"]["calibration"]["model_error"]
    assert cal.model_errors == {mask_identity(mask): {"median_psf": error}}
    assert cal.operator(mask).model_error == error
    assert cal.operator(mask, field_psf=True).model_error == 0.0  # not measured for that blur
    reconstruct_command(root / "measurement.npy", root / "mask.npy", tmp_path / "again",
                        calibration=root / "calibration.npz", recon=ReconConfig(matched["config"].recon.method, {}),
                        log=lambda *_: None)
    again, _ = io.read_exr(tmp_path / "again" / "reconstruction.exr")
    run_video, _ = io.read_exr(root / "reconstruction.exr")
    for name in run_video:
        np.testing.assert_array_equal(again[name], run_video[name])


def test_the_report_shows_the_measured_kernels_in_their_regions(tmp_path):
    """A calibration that kept kernels gets a third column of panels for them; one that kept the
    Gaussian keeps two."""
    import imageio.v3 as iio

    from optics_sim.figures import calibration_figure

    rng = np.random.default_rng(0)
    dots = rng.uniform(5, 45, (12, 2))
    summary = {"distortion_model": "poly5", "psf_sigma_field_px": [[2.0] * 3] * 3, "psf_sigma_px": 2.0,
               "magnification_px": 1.31, "rotation_deg": 0.1, "shear_px_per_frame": [0.0, 1.31],
               "residual_px": 0.02, "dots": 12, "psf_errors": {"gaussian": 0.229, "kernels_3x3": 0.134}}
    arrays = {"gain": np.ones((50, 60)), "dots_sensor": dots, "residual": rng.normal(0, 0.02, (12, 2)),
              "distortion": rng.normal(0, 0.5, (12, 2)), "psf": [np.ones((7, 7))] * 9,
              "psf_kernels": np.full((3, 3, 5, 5), 1 / 25)}
    widths = {}
    for name, kernels in (("kernels", arrays["psf_kernels"]), ("gaussian", None)):
        path = calibration_figure(tmp_path / f"{name}.png", summary, {**arrays, "psf_kernels": kernels})
        widths[name] = iio.imread(path).shape[1]
    assert widths == {"kernels": 1500, "gaussian": 1000}
