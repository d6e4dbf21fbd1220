"""The lab path: a bench run exported as a lab's files, calibrated and reconstructed from those files alone."""

import dataclasses
import json
import re
import shutil

import numpy as np
import pytest

import reconstruct
from optics_sim.bench.calibration import load_calibration, save_calibration
from optics_sim.cli import main
from optics_sim.coded_aperture import load_mask, mask_identity
from optics_sim.config import load_toml, replace_dotted
from optics_sim.lab.calibrate import calibrate_lab, check_shot, lab_measurement
from optics_sim.lab.files import mean_frame, read_raw
from optics_sim.lab.manifest import LabCamera, read_manifest, write_manifest
from optics_sim.run.commands import calibrate_command, reconstruct_command
from optics_sim.run.config import ReconConfig, RunConfig
from optics_sim.run.pipeline import load_scene_video, run
from physics._validate import ParameterError

CAMERA = LabCamera(adc_bits=12, alignment="right", exposure_s=1e-3, pixel_pitch_um=5.5)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A 64 x 64, T = 8 bench run with its lab export, the lab calibration and the reconstruction from it."""
    root = tmp_path_factory.mktemp("lab")
    config = RunConfig()
    for key, value in {"scene.rows": 64, "scene.cols": 64, "mask.T": 8}.items():
        config = replace_dotted(config, key, value)
    metrics = run(config, root / "run", export_lab=root / "lab", log=lambda *_: None)
    summary = calibrate_command(root / "lab", root / "cal", log=lambda *_: None)
    reconstruct_command(root / "lab" / "streak.png", root / "lab" / "patterns" / "mask.png", root / "rec",
                        calibration=root / "cal" / "calibration.npz", recon=ReconConfig(config.recon.method, {}),
                        log=lambda *_: None)
    return {"root": root, "config": config, "metrics": metrics, "summary": summary}


def _reconstruction(folder):
    from optics_sim import io

    channels, _ = io.read_exr(folder / "reconstruction.exr")
    return np.stack([channels[k] for k in sorted(channels)])


def test_lab_files_alone_reproduce_the_runs_reconstruction(lab):
    root, config = lab["root"], lab["config"]
    video = load_scene_video(config.scene, config.mask.T)
    psnr = reconstruct.video_metrics(video, _reconstruction(root / "rec"))["psnr_db"]
    assert psnr == pytest.approx(lab["metrics"]["psnr_db"], abs=0.1)
    # The same radiometric scale as the simulator's exactly corrected measurement.
    cal = load_calibration(root / "cal" / "calibration.npz")
    y = lab_measurement(root / "lab" / "streak.png", cal)
    simulated = np.load(root / "run" / "measurement.npy")
    assert y.mean() == pytest.approx(simulated.mean(), rel=5e-3)


def test_lab_calibration_agrees_with_the_simulated_one(lab):
    measured, simulated = lab["summary"], lab["metrics"]["calibration"]
    assert measured["magnification_px"] == pytest.approx(simulated["magnification_px"], rel=2e-3)
    assert measured["shear_px_per_frame"][1] == pytest.approx(simulated["shear_px_per_frame"], rel=5e-3)
    assert measured["residual_px"] < 0.15
    assert measured["dots"] == 15  # a 4 x 4 grid less its top-right dot
    assert (lab["root"] / "cal" / "calibration_report.png").stat().st_size > 10_000


def _turned(source, folder, *, dmd: bool):
    """A copy of a lab folder with its camera frames mirrored left to right, or with the camera
    and the DMD both turned by 180 degrees (``dmd``: the galvo then sweeps towards column 0)."""
    import imageio.v3 as iio

    shutil.copytree(source, folder)
    for path in folder.rglob("*"):
        pattern = path.parent.name == "patterns"
        if path.suffix not in (".png", ".tif") or (pattern and not dmd):
            continue
        image = iio.imread(path, index=None, plugin="tifffile") if path.suffix == ".tif" else iio.imread(path)
        image = np.ascontiguousarray(image[..., ::-1, ::-1] if dmd else image[..., ::-1])
        iio.imwrite(path, image, **({"plugin": "tifffile"} if path.suffix == ".tif" else {}))
    toml = re.sub(r"sweep_px_per_frame = ", "sweep_px_per_frame = -", (folder / "lab.toml").read_text())
    if dmd:
        toml = re.sub(r'(\[\[shots\]\][^[]*mask_sha256 = ")[0-9a-f]+',
                      lambda m: m.group(1) + mask_identity(load_mask(folder / "patterns" / "mask.png")), toml)
    (folder / "lab.toml").write_text(toml)
    return folder


def test_a_galvo_sweeping_towards_column_0_reconstructs_as_well(lab, tmp_path):
    root, config = lab["root"], lab["config"]
    folder = _turned(root / "lab", tmp_path / "lab", dmd=True)
    summary = calibrate_command(folder, tmp_path / "cal", log=lambda *_: None)
    assert summary["shear_px_per_frame"][1] == pytest.approx(-lab["summary"]["shear_px_per_frame"][1], rel=1e-3)
    reconstruct_command(folder / "streak.png", folder / "patterns" / "mask.png", tmp_path / "rec",
                        calibration=tmp_path / "cal" / "calibration.npz", recon=ReconConfig(config.recon.method, {}),
                        log=lambda *_: None)
    video = load_scene_video(config.scene, config.mask.T)[:, ::-1, ::-1]
    psnr = reconstruct.video_metrics(video, _reconstruction(tmp_path / "rec"))["psnr_db"]
    assert psnr == pytest.approx(lab["metrics"]["psnr_db"], abs=0.1)


def test_gaptv_blurs_with_the_measured_blur_unless_told_not_to(lab, tmp_path):
    """``reconstruct --calibration``: GAP-TV's operator blurs with the calibrated blur across the
    field by default, NNI's with the median Gaussian, and ``--[no-]field-psf`` overrides both."""
    root = lab["root"]
    common = ["reconstruct", str(root / "lab" / "streak.png"), "--calibration", str(root / "cal" / "calibration.npz"),
              "--option", "iterations=2"]
    for method, extra, expected in (("gaptv", [], True), ("gaptv", ["--no-field-psf"], False),
                                    ("nni", [], False), ("nni", ["--field-psf"], True)):
        out = tmp_path / f"{method}{len(extra)}"
        options = common if method == "gaptv" else common[:-2]
        assert main([*options, "--method", method, *extra, "--out", str(out)]) == 0
        assert json.loads((out / "metrics.json").read_text())["field_psf"] is expected, (method, extra)


def test_a_camera_mirrored_against_the_dmd_is_named_and_read_turned(lab, tmp_path):
    """Its dots calibrated as well as a right camera's (the grid is symmetric) and gave a
    mirrored video 3 dB down; the grid's missing corner now shows that a spot is lacking, the
    orientation that finds every spot is named, and camera.orientation reads the frames so."""
    root, config = lab["root"], lab["config"]
    folder = _turned(root / "lab", tmp_path / "lab", dmd=False)
    sweep = lab["summary"]["shear_px_per_frame"][1]
    named = rf"camera.orientation='none' .*with 'flip_lr' and design.sweep_px_per_frame = {sweep:.2f}"
    with pytest.raises(ParameterError, match=named):
        calibrate_lab(folder, log=lambda *_: None)
    # the design's sweep written for the frames as turned: found all the same (it met the
    # check of the last frame's dots first, which named the sweep)
    text = (folder / "lab.toml").read_text()
    (folder / "lab.toml").write_text(text.replace("sweep_px_per_frame = -", "sweep_px_per_frame = "))
    with pytest.raises(ParameterError, match=named):
        calibrate_lab(folder, log=lambda *_: None)
    (folder / "lab.toml").write_text(text)
    toml = (folder / "lab.toml").read_text().replace('orientation = "none"', 'orientation = "flip_lr"')
    (folder / "lab.toml").write_text(toml.replace("sweep_px_per_frame = -", "sweep_px_per_frame = "))
    calibrate_command(folder, tmp_path / "cal", log=lambda *_: None)
    reconstruct_command(folder / "streak.png", None, tmp_path / "rec", calibration=tmp_path / "cal" / "calibration.npz",
                        recon=ReconConfig(config.recon.method, {}), log=lambda *_: None)
    video = load_scene_video(config.scene, config.mask.T)
    psnr = reconstruct.video_metrics(video, _reconstruction(tmp_path / "rec"))["psnr_db"]
    assert psnr == pytest.approx(lab["metrics"]["psnr_db"], abs=0.1)


def test_captures_whose_recorded_powers_disagree_are_refused(lab, tmp_path):
    """The open capture's power recorded twice too high scaled the video (9.3 instead of 19.7 dB):
    its light per mirror must match the dots'."""
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    captures = tuple(dataclasses.replace(c, led_relative_power=2 * c.led_relative_power) if c.kind == "open" else c
                     for c in manifest.captures)
    write_manifest(folder, dataclasses.replace(manifest, captures=captures))
    with pytest.raises(ParameterError, match=r"dots with (1\.9|2\.0)\d* times the light per mirror of the open"):
        calibrate_lab(folder, log=lambda *_: None)


def test_a_camera_turned_by_90_degrees_is_named_and_not_misdiagnosed(lab, tmp_path):
    """Its frames found every spot when mirrored (the grid less a corner is symmetric about its
    anti-diagonal), and the diagnosis named flip_lr; the sweep then ran along the rows."""
    import imageio.v3 as iio

    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    for path in folder.rglob("*"):
        if path.suffix in (".png", ".tif") and path.parent.name != "patterns":
            tif = path.suffix == ".tif"
            image = iio.imread(path, index=None, plugin="tifffile") if tif else iio.imread(path)
            iio.imwrite(path, np.ascontiguousarray(np.rot90(image, 1, axes=(-2, -1))),
                        **({"plugin": "tifffile"} if tif else {}))
    with pytest.raises(ParameterError, match=r"camera.orientation='none' .*none of 'none'.*a camera turned by 90"):
        calibrate_lab(folder, log=lambda *_: None)


def test_dark_frames_that_are_lit_are_refused_however_few(lab, tmp_path):
    """The shot as the only dark frame calibrated (residual 3.2 px) and was refused later as a
    negative gain; at reconstruct, --dark frames skipped the check of lit frames (19.24 dB)."""
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    write_manifest(folder, dataclasses.replace(manifest, dark=("streak.png",), pixel_flat=()))
    with pytest.raises(ParameterError) as info:
        calibrate_lab(folder, log=lambda *_: None)
    assert info.value.name in ("dark", "open capture", "dots capture")
    cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    darks = [folder / "dark" / "dark.tif", folder / "captures" / "open_frame000_00.png"]
    with pytest.raises(ParameterError, match=r"dark=.*frames with the LED off: its mean is \d{3,}"):
        lab_measurement(folder / "streak.png", cal, dark=darks)
    # two frames, one a half-power shot: it calibrated, with a residual 20 times the usual
    import imageio.v3 as iio

    one = read_raw(folder / "dark" / "dark.tif", manifest.camera, name="dark").astype(np.float64)
    one = one[0] if one.ndim == 3 else one
    shot = read_raw(folder / "streak.png", manifest.camera, name="raw").astype(np.float64)
    pair = np.stack([one, one + 0.5 * (shot - one)]).round().astype(np.uint16)
    iio.imwrite(folder / "dark" / "pair.tif", pair, extension=".tiff")
    write_manifest(folder, dataclasses.replace(manifest, dark=("dark/pair.tif",)))
    with pytest.raises(ParameterError, match=r"dark=.*pair.tif\[1\].*frames with the LED off.*the other dark"):
        calibrate_lab(folder, log=lambda *_: None)


def test_the_calibration_grid_is_chiral():
    from optics_sim.bench import effective_setup
    from optics_sim.bench.calibration import calibration_dots, chiral, dot_grid

    pattern, dots = dot_grid((64, 48), 12)
    assert chiral(dots) and pattern.sum() == len(dots) == 4 * 5 - 1
    full = np.argwhere(pattern + np.pad(np.ones((1, 1)), ((6, 57), (42, 5))) > 0)
    assert not chiral(full)
    # A bench's grid has an odd row spacing: dots on both row parities, the diamond's odd rows measured.
    for size, row_spacing in ((64, 1.0), (256, 1.0), (48, 0.5)):
        setup = effective_setup(dataclasses.replace(RunConfig().bench_setup, bench=dataclasses.replace(
            RunConfig().bench_setup.bench, dmd=dataclasses.replace(RunConfig().bench.dmd, row_spacing=row_spacing))),
            (size, size), 4, validate_only=True)
        rows = np.unique(np.argwhere(calibration_dots(setup) > 0)[:, 0])
        assert set(rows % 2) == {0, 1} and len(rows) >= 4 and len(set(np.diff(rows))) == 1


def test_a_dmd_layout_declared_wrong_is_named(lab, tmp_path):
    """The dots lay on one row parity, so a diamond DMD declared square calibrated without a word
    (its odd rows half a pitch off in the operator)."""
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    assert manifest.dmd.layout == "diamond"
    write_manifest(folder, dataclasses.replace(manifest, dmd=dataclasses.replace(manifest.dmd, layout="square")))
    with pytest.raises(ParameterError, match=r"^dmd.layout='square' .*fit a diamond lattice to 0\.0"):
        calibrate_lab(folder, log=lambda *_: None)


def test_the_export_holds_only_what_a_bench_produces(lab):
    from optics_sim.io import OUTPUT_MARK

    folder = lab["root"] / "lab"
    # and the empty mark that lets --overwrite replace it (never a folder of other files)
    suffixes = {p.suffix for p in folder.rglob("*") if p.is_file() and p.name != OUTPUT_MARK}
    assert suffixes == {".png", ".tif", ".toml"} and (folder / OUTPUT_MARK).is_file()
    manifest = read_manifest(folder)
    assert {c.kind for c in manifest.captures} == {"open", "dots"}
    assert sorted(c.frame for c in manifest.captures if c.kind == "dots") == [0, 7]
    dark = read_raw(folder / "dark" / "dark.tif", manifest.camera)
    assert dark.ndim == 3 and dark.shape[0] == 16
    # Calibration captures fill the well better than the shot: the LED was turned up for them.
    assert all(c.led_relative_power > 0 for c in manifest.captures)


def test_the_pixel_flat_keeps_the_sensors_prnu_in_the_gain(lab, tmp_path):
    """The bare-sensor flat gives each pixel's response; without it the flat field's smoothing
    averages the PRNU away."""
    from scipy import ndimage

    folder = lab["root"] / "lab"
    with_flat = load_calibration(lab["root"] / "cal" / "calibration.npz").gain.astype(np.float64)
    shutil.copytree(folder, tmp_path / "lab")
    manifest = read_manifest(tmp_path / "lab")
    write_manifest(tmp_path / "lab", dataclasses.replace(manifest, pixel_flat=()))
    without = calibrate_lab(tmp_path / "lab").gain.astype(np.float64)
    flat = mean_frame([folder / f for f in manifest.pixel_flat], manifest.camera, name="pixel flat")
    response = flat / flat.mean()
    lit = ndimage.binary_erosion(with_flat > 0.5, iterations=6)

    def fine(image):
        return (image / ndimage.uniform_filter(image, 9))[lit]

    assert np.corrcoef(fine(with_flat), fine(response))[0, 1] > 0.9
    assert abs(np.corrcoef(fine(without), fine(response))[0, 1]) < 0.3


def test_contradicting_files_are_refused_by_name(lab):
    root = lab["root"]
    cal = load_calibration(root / "cal" / "calibration.npz")
    raw = root / "lab" / "streak.png"
    mask = load_mask(root / "lab" / "patterns" / "mask.png")
    assert check_shot(raw, mask, cal, None)[:2] == (8, 1.0)
    with pytest.raises(ParameterError, match="mask"):
        check_shot(raw, 1 - mask, cal, None)
    with pytest.raises(ParameterError, match="T"):
        check_shot(raw, mask, cal, 6)
    with pytest.raises(ParameterError, match="calibrated DMD shape"):
        check_shot(raw, mask[:, :60], cal, None)
    simulated = load_calibration(root / "run" / "calibration.npz")
    with pytest.raises(ParameterError, match="lab calibration"):
        lab_measurement(raw, simulated)


def test_a_lab_folder_without_dots_captures_is_refused(lab, tmp_path):
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    no_dots = tuple(c for c in manifest.captures if c.kind == "open")
    write_manifest(folder, dataclasses.replace(manifest, captures=no_dots))
    with pytest.raises(ParameterError, match="'dots' capture at frame 0"):
        calibrate_lab(folder)


def test_calibration_files_round_trip_with_the_lab_fields(lab, tmp_path):
    cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    again = load_calibration(save_calibration(tmp_path / "c.npz", cal))
    assert again.camera == cal.camera
    np.testing.assert_array_equal(again.dark_dn, cal.dark_dn)
    np.testing.assert_array_equal(again.gain, cal.gain)


def test_raw_files_are_read_at_their_stated_alignment(tmp_path):
    import imageio.v3 as iio

    dn = np.arange(12, dtype=np.uint16).reshape(3, 4) * 300 + 7
    iio.imwrite(tmp_path / "right.png", dn)
    iio.imwrite(tmp_path / "left.png", dn << 4)
    np.testing.assert_array_equal(read_raw(tmp_path / "right.png", CAMERA), dn)
    left = dataclasses.replace(CAMERA, alignment="left")
    np.testing.assert_array_equal(read_raw(tmp_path / "left.png", left), dn)
    with pytest.raises(ParameterError, match="left-aligned"):
        read_raw(tmp_path / "left.png", CAMERA)
    with pytest.raises(ParameterError, match="right-aligned"):
        read_raw(tmp_path / "right.png", left)
    with pytest.raises(ParameterError, match="need 12 bits: check camera.adc_bits"):
        read_raw(tmp_path / "right.png", dataclasses.replace(CAMERA, adc_bits=8))
    iio.imwrite(tmp_path / "stack.tif", np.stack([dn, dn + 2]), extension=".tiff")
    mean = mean_frame([tmp_path / "stack.tif", tmp_path / "right.png"], CAMERA, name="dark")
    np.testing.assert_allclose(mean, dn + 2 / 3)
    np.save(tmp_path / "float.npy", dn.astype(np.float32))
    with pytest.raises(ParameterError, match="integer DN"):
        read_raw(tmp_path / "float.npy", CAMERA)


def test_mask_identity_is_the_on_off_state():
    mask = (np.random.default_rng(0).random((8, 9)) > 0.5).astype(np.float32)
    assert mask_identity(mask) == mask_identity(mask * 255)
    assert mask_identity(mask) != mask_identity(1 - mask)
    assert mask_identity(mask) != mask_identity(mask.reshape(9, 8))


def test_cli_lab_path(lab, tmp_path, capsys):
    root = lab["root"]
    assert main(["calibrate", str(root / "lab"), "--out", str(tmp_path / "cal")]) == 0
    assert main(["reconstruct", str(root / "lab" / "streak.png"), "--calibration",
                 str(tmp_path / "cal" / "calibration.npz"), "--mask", str(root / "lab" / "patterns" / "mask.png"),
                 "--out", str(tmp_path / "rec")]) == 0
    np.testing.assert_allclose(_reconstruction(tmp_path / "rec"), _reconstruction(root / "rec"), atol=1e-6)
    # Without --mask the frame's lab.toml names its mask.
    assert main(["reconstruct", str(root / "lab" / "streak.png"), "--calibration",
                 str(tmp_path / "cal" / "calibration.npz"), "--out", str(tmp_path / "rec_recorded")]) == 0
    np.testing.assert_allclose(_reconstruction(tmp_path / "rec_recorded"), _reconstruction(root / "rec"), atol=1e-6)
    capsys.readouterr()
    stray = tmp_path / "elsewhere" / "streak.png"
    stray.parent.mkdir()
    stray.write_bytes((root / "lab" / "streak.png").read_bytes())
    assert main(["reconstruct", str(stray), "--calibration", str(tmp_path / "cal" / "calibration.npz"),
                 "--out", str(tmp_path / "rec_stray")]) == 2
    err = capsys.readouterr().err
    assert "--mask" in err and "streak.png" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "rec_stray").exists()
    assert main(["run", "--model", "ideal", "--export-lab", str(tmp_path / "x"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "--export-lab" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists() and not (tmp_path / "r").exists()
    assert main(["calibrate", str(tmp_path), "--out", str(tmp_path / "c2")]) == 2
    assert "lab.toml" in capsys.readouterr().err


def test_a_runs_measurement_reconstructs_again_with_the_runs_calibration(lab, tmp_path, capsys):
    """Another method on one bench shot without rendering it again: the run's own files reproduce its video."""
    run_dir = lab["root"] / "run"
    args = ["--calibration", str(run_dir / "calibration.npz"), "--mask", str(run_dir / "mask.npy")]
    for name in ("measurement.exr", "measurement.npy"):
        assert main(["reconstruct", str(run_dir / name), *args, "--out", str(tmp_path / name)]) == 0
        np.testing.assert_array_equal(_reconstruction(tmp_path / name), _reconstruction(run_dir))
    # The run's config.toml is its ground truth: the same score as the run's own.
    assert main(["reconstruct", str(run_dir / "measurement.npy"), *args, "--truth", str(run_dir / "config.toml"),
                 "--out", str(tmp_path / "scored")]) == 0
    scored = json.loads((tmp_path / "scored" / "metrics.json").read_text())
    assert scored["psnr_db"] == lab["metrics"]["psnr_db"]
    (tmp_path / "other.toml").write_text("[mask]\nT = 16\n")
    capsys.readouterr()
    assert main(["reconstruct", str(run_dir / "measurement.npy"), *args, "--truth", str(tmp_path / "other.toml"),
                 "--out", str(tmp_path / "other")]) == 2
    assert "truth=" in capsys.readouterr().err and not (tmp_path / "other").exists()
    capsys.readouterr()
    assert main(["reconstruct", str(run_dir / "raw.exr"), *args, "--out", str(tmp_path / "raw")]) == 2
    err = capsys.readouterr().err
    assert "measurement=" in err and "lab calibration" in err and not (tmp_path / "raw").exists()
    assert main(["reconstruct", str(run_dir / "measurement.npy"), *args, "--dark", str(run_dir / "raw.exr"),
                 "--out", str(tmp_path / "dark")]) == 2
    assert "dark=" in capsys.readouterr().err


def test_an_output_never_replaces_the_commands_own_inputs_and_a_raw_png_needs_a_lab_calibration(
        lab, tmp_path, capsys):
    run_dir, lab_dir = lab["root"] / "run", lab["root"] / "lab"
    args = ["--calibration", str(run_dir / "calibration.npz"), "--mask", str(run_dir / "mask.npy")]
    before = sorted(p.name for p in run_dir.iterdir())
    assert main(["reconstruct", str(run_dir / "measurement.npy"), *args, "--out", str(run_dir), "--overwrite"]) == 2
    assert "apart from measurement" in capsys.readouterr().err
    assert main(["calibrate", str(lab_dir), "--out", str(lab_dir), "--overwrite"]) == 2
    assert "apart from lab folder" in capsys.readouterr().err
    assert main(["run", "--size", "16x16", "--T", "4", "--out", str(tmp_path / "r"), "--export-lab",
                 str(tmp_path / "r" / "lab")]) == 2
    assert "--out" in capsys.readouterr().err and not (tmp_path / "r").exists()
    assert sorted(p.name for p in run_dir.iterdir()) == before and (lab_dir / "lab.toml").is_file()
    # the 16-bit raw frame is not the run's measurement; the run's measurement.png is, at its recorded scale
    assert main(["reconstruct", str(run_dir / "raw.png"), *args, "--out", str(tmp_path / "raw")]) == 2
    assert "lab calibration" in capsys.readouterr().err
    assert main(["reconstruct", str(run_dir / "measurement.png"), *args, "--truth", str(run_dir / "config.toml"),
                 "--out", str(tmp_path / "png")]) == 0
    png = json.loads((tmp_path / "png" / "metrics.json").read_text())["psnr_db"]
    assert abs(png - lab["metrics"]["psnr_db"]) < 0.1


def test_a_frame_of_another_camera_than_the_calibrations_is_refused(lab, tmp_path, capsys):
    other = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", other)
    toml = (other / "lab.toml").read_text()
    (other / "lab.toml").write_text(toml.replace('cfa = "none"', 'cfa = "GBRG"'))
    assert main(["reconstruct", str(other / "streak.png"), "--calibration", str(lab["root"] / "cal" /
                 "calibration.npz"), "--out", str(tmp_path / "rec")]) == 2
    err = capsys.readouterr().err
    assert "calibration=" in err and "cfa = 'GBRG'" in err and not (tmp_path / "rec").exists()


def test_a_run_of_another_quality_reconstructs_again_at_its_own_density(lab, tmp_path):
    """A draft run's calibration.npz records its operator's density, so the shot is reproduced exactly."""
    config = replace_dotted(lab["config"], "camera.quality", "draft")
    run(config, tmp_path / "run", log=lambda *_: None)
    calibration = load_calibration(tmp_path / "run" / "calibration.npz")
    assert calibration.operator_density == {"supersample": 3, "time_samples": 3}
    assert main(["reconstruct", str(tmp_path / "run" / "measurement.npy"), "--calibration",
                 str(tmp_path / "run" / "calibration.npz"), "--mask", str(tmp_path / "run" / "mask.npy"),
                 "--out", str(tmp_path / "again")]) == 0
    np.testing.assert_array_equal(_reconstruction(tmp_path / "again"), _reconstruction(tmp_path / "run"))
    # A lab calibration records none: its operator is integrated at the default quality's density.
    lab_cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    assert lab_cal.operator_density is None
    mask = load_mask(lab["root"] / "lab" / "patterns" / "mask.png")
    x = np.random.default_rng(0).random((lab_cal.T, *mask.shape), dtype=np.float32)
    np.testing.assert_array_equal(lab_cal.operator(mask).forward(x),
                                  lab_cal.operator(mask, supersample=4, time_samples=4).forward(x))
    assert not np.array_equal(lab_cal.operator(mask).forward(x),
                              lab_cal.operator(mask, supersample=3, time_samples=3).forward(x))


def test_a_bayer_camera_round_trips_through_the_lab_files(tmp_path):
    """The paper's colour camera: GBRG raws, white-balanced by the calibration, all pixels used."""
    config = RunConfig()
    for key, value in {"scene.rows": 48, "scene.cols": 48, "mask.T": 6, "sensor.cfa": "GBRG"}.items():
        config = replace_dotted(config, key, value)
    metrics = run(config, tmp_path / "run", export_lab=tmp_path / "lab", log=lambda *_: None)
    assert read_manifest(tmp_path / "lab").camera.cfa in ("GBRG", "RGGB", "GRBG", "BGGR")
    calibrate_command(tmp_path / "lab", tmp_path / "cal", log=lambda *_: None)
    cal = load_calibration(tmp_path / "cal" / "calibration.npz")
    camera = read_manifest(tmp_path / "lab").camera
    channels = camera.channels(cal.sensor_shape)
    levels = [float(np.median(cal.colour_response[channels == c])) for c in range(3)]
    # The filters' QE at the green LED (sensor.cfa_qe: 0.06, 0.50, 0.15), relative to green.
    assert levels == pytest.approx([0.12, 1.0, 0.30], abs=0.02)
    reconstruct_command(tmp_path / "lab" / "streak.png", tmp_path / "lab" / "patterns" / "mask.png", tmp_path / "rec",
                        calibration=tmp_path / "cal" / "calibration.npz", recon=ReconConfig(config.recon.method, {}),
                        log=lambda *_: None)
    video = load_scene_video(config.scene, config.mask.T)
    psnr = reconstruct.video_metrics(video, _reconstruction(tmp_path / "rec"))["psnr_db"]
    assert psnr == pytest.approx(metrics["psnr_db"], abs=0.1)
    # A shot one column off the calibration's mosaic (3.4 dB, silently) and Bayer data called
    # monochrome (-1.2 dB) are refused.
    from optics_sim import io
    from optics_sim.lab.files import read_raw

    shot = read_raw(tmp_path / "lab" / "streak.png", camera, name="raw")
    io.write_png(tmp_path / "moved.png", np.concatenate([shot[:, 1:], shot[:, -1:]], axis=1).astype(np.uint16))
    with pytest.raises(ParameterError, match=r"raw=.*moved.png.*white-balanced, its 2 x 2 cell averages"):
        lab_measurement(tmp_path / "moved.png", cal)
    # Its files mirrored, read back with camera.orientation (cfa: the mirrored files' own corner).
    from optics_sim.sensor.model import CHANNELS

    mirrored = _turned(tmp_path / "lab", tmp_path / "mirrored", dmd=False)
    corner = "".join(CHANNELS[c] for c in camera.channels(cal.sensor_shape)[:2, ::-1][:, :2].ravel())
    text = (mirrored / "lab.toml").read_text().replace("sweep_px_per_frame = -", "sweep_px_per_frame = ")
    (mirrored / "lab.toml").write_text(text.replace(f'cfa = "{camera.cfa}"', f'cfa = "{corner}"')
                                       .replace('orientation = "none"', 'orientation = "flip_lr"'))
    calibrate_command(mirrored, tmp_path / "cal_m", log=lambda *_: None)
    reconstruct_command(mirrored / "streak.png", None, tmp_path / "rec_m",
                        calibration=tmp_path / "cal_m" / "calibration.npz", recon=ReconConfig(config.recon.method, {}),
                        log=lambda *_: None)
    assert reconstruct.video_metrics(video, _reconstruction(tmp_path / "rec_m"))["psnr_db"] == pytest.approx(psnr,
                                                                                                          abs=0.1)
    toml = (tmp_path / "lab" / "lab.toml").read_text()
    (tmp_path / "lab" / "lab.toml").write_text(toml.replace(f'cfa = "{camera.cfa}"', 'cfa = "none"'))
    with pytest.raises(ParameterError, match=r"camera.cfa='none' .*the sensor's mosaic"):
        calibrate_lab(tmp_path / "lab")
    # Red and blue swapped is harmless (each channel's response is measured); greens of the
    # wrong phase are refused.
    swapped = {"GBRG": "GRBG", "GRBG": "GBRG", "RGGB": "BGGR", "BGGR": "RGGB"}[camera.cfa]
    (tmp_path / "lab" / "lab.toml").write_text(toml.replace(f'cfa = "{camera.cfa}"', f'cfa = "{swapped}"'))
    calibrate_lab(tmp_path / "lab", log=lambda *_: None)
    shifted = {"GBRG": "RGGB", "GRBG": "BGGR", "RGGB": "GBRG", "BGGR": "GRBG"}[camera.cfa]
    (tmp_path / "lab" / "lab.toml").write_text(toml.replace(f'cfa = "{camera.cfa}"', f'cfa = "{shifted}"'))
    with pytest.raises(ParameterError, match=rf"camera.cfa='{shifted}' .*the two it calls green differ"):
        calibrate_lab(tmp_path / "lab")


def test_calibrate_refuses_a_shot_whose_T_contradicts_the_dots(lab, tmp_path):
    other = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", other)
    toml = (other / "lab.toml").read_text()
    (other / "lab.toml").write_text(toml.replace("\nT = 8\n", "\nT = 6\n"))
    with pytest.raises(ParameterError, match="T of the dots captures") as info:
        calibrate_lab(other)
    assert info.value.name == "lab.toml shots[0].T"


def test_a_dark_brighter_than_the_shot_is_refused(lab):
    cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    folder = lab["root"] / "lab"
    with pytest.raises(ParameterError, match="brighter than the shot") as info:
        lab_measurement(folder / "streak.png", cal, dark=[folder / "flat" / "pixel_flat.tif"])
    assert info.value.name == "dark"
    lab_measurement(folder / "streak.png", cal, dark=[folder / "dark" / "dark.tif"])  # the real one is fine


def test_a_hand_written_shot_without_its_mask_identity_is_told_the_value(lab, tmp_path):
    """It could only be computed in Python (optics_sim.coded_aperture.mask_identity)."""
    other = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", other)
    toml = (other / "lab.toml").read_text()
    (other / "lab.toml").write_text("\n".join(line for line in toml.splitlines() if not line.startswith("mask_sha256")))
    identity = mask_identity(load_mask(other / "patterns" / "mask.png"))
    with pytest.raises(ParameterError, match=rf"\.mask_sha256=None.*mask_sha256 = \"{identity}\"") as info:
        read_manifest(other)
    assert re.fullmatch(r"(shots|mask_frames)\[0\]\.mask_sha256", info.value.name)


def test_a_camera_recorded_with_more_bits_than_its_data_is_noted(lab, tmp_path):
    """adc_bits = 16 for a 12-bit camera hid its clipped pixels (at 4095, far below 65535)."""
    import contextlib

    import imageio.v3 as iio

    other = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", other)
    manifest = read_manifest(other)
    write_manifest(other, dataclasses.replace(manifest, camera=dataclasses.replace(manifest.camera, adc_bits=16)))
    logs = []
    calibrate_lab(other, log=logs.append)  # its captures below 4095: a dim 16-bit camera is one too
    assert not any("-bit camera?" in line for line in logs)
    for path in sorted((other / "captures").glob("open_*.png")):  # a 12-bit camera's flat, clipped at its top
        iio.imwrite(path, np.minimum(iio.imread(path).astype(np.int64) * 3, 4095).astype(np.uint16))
    with contextlib.suppress(ParameterError):  # what a clipped flat does later is not the point here
        calibrate_lab(other, log=logs.append)
    assert any("a 12-bit camera?" in line and "adc_bits = 12" in line for line in logs)


def test_a_missing_lab_key_and_a_file_that_is_no_calibration_are_named(lab, tmp_path):
    other = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", other)
    toml = (other / "lab.toml").read_text()
    (other / "lab.toml").write_text("\n".join(line for line in toml.splitlines() if not line.startswith("adc_bits")))
    with pytest.raises(ParameterError, match="required") as info:
        read_manifest(other)
    assert info.value.name == "camera.adc_bits"
    for name, content in (("junk.npz", b"\x00" * 100), ("mask.npy", None)):
        path = tmp_path / name
        if content is None:
            np.save(path, np.ones(3))
        else:
            path.write_bytes(content)
        with pytest.raises(ParameterError, match="calibration.npz that optics-sim"):
            load_calibration(path)


def test_raw_files_too_narrow_for_the_adc_or_negative_are_refused(tmp_path):
    from optics_sim import io

    io.write_png(tmp_path / "eight.png", np.full((4, 4), 200, np.uint8))
    with pytest.raises(ParameterError, match="at least 12-bit"):
        read_raw(tmp_path / "eight.png", CAMERA)
    np.save(tmp_path / "negative.npy", np.full((4, 4), -3, np.int16))
    with pytest.raises(ParameterError, match="DN >= 0"):
        read_raw(tmp_path / "negative.npy", CAMERA)


def test_a_small_region_calibrates_from_its_sparsest_dots(tmp_path):
    """A 48 x 48 DLP4500 region keeps its 4 x 4 dots, whose spots fill their windows: the run
    calibrates with them, and so must the lab path, to the run's PSNR."""
    assert main(["run", "--dmd", "dlp4500", "--size", "48x48", "--T", "8", "--quality", "draft",
                 "--export-lab", str(tmp_path / "lab"), "--out", str(tmp_path / "run")]) == 0
    notes = []
    calibrate_command(tmp_path / "lab", tmp_path / "cal", log=notes.append)
    assert "the sparsest calibration grid" in notes[0]
    reconstruct_command(tmp_path / "lab" / "streak.png", tmp_path / "lab" / "patterns" / "mask.png", tmp_path / "rec",
                        calibration=tmp_path / "cal" / "calibration.npz", recon=ReconConfig("nni", {}),
                        log=lambda *_: None)
    config = load_toml(RunConfig, tmp_path / "run" / "config.toml")
    psnr = reconstruct.video_metrics(load_scene_video(config.scene, config.mask.T),
                                     _reconstruction(tmp_path / "rec"))["psnr_db"]
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert psnr == pytest.approx(metrics["psnr_db"], abs=0.1)


def test_a_capture_without_its_led_power_and_a_design_sweep_far_off_are_refused(lab, tmp_path):
    """A capture's missing led_relative_power was taken as 1.0 (8.0 instead of 18.9 dB); a design sweep
    of 3 px per frame matched the last frame's dots to their neighbours (4.33 px per frame, residual
    0.02 px: 13.8 dB)."""
    import re

    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    toml = (folder / "lab.toml").read_text()
    (folder / "lab.toml").write_text(re.sub(r"led_relative_power = [0-9.e+-]+\n", "", toml, count=1))
    with pytest.raises(ParameterError, match="required") as info:
        read_manifest(folder)
    assert info.value.name == "captures.led_relative_power"
    (folder / "lab.toml").write_text(re.sub(r"\nsweep_px_per_frame = [0-9.]+\n", "\nsweep_px_per_frame = 3.0\n", toml))
    with pytest.raises(ParameterError, match=r"calibration=.*dots of frame 0 not found in frame 7.*design's sweep"):
        calibrate_lab(folder)


def test_clipped_captures_are_refused_and_a_clipped_or_stacked_shot_is_told(lab, tmp_path):
    """A capture at the ADC's top made a wrong flat field and scale (67 % clipped: 11.1 dB) with nothing
    said; a clipped shot and a stack taken as one shot were not mentioned either."""
    from optics_sim import io
    from optics_sim.lab.files import read_raw

    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    top = 2**manifest.camera.adc_bits - 1
    open_file = folder / next(c for c in manifest.captures if c.kind == "open").files[0]
    raw = read_raw(open_file, manifest.camera, name="open")
    io.write_png(open_file, np.minimum(raw * 6, top).astype(np.uint16))
    with pytest.raises(ParameterError, match=rf"open capture=.*below the ADC's top \({top} DN\).*lit pixels reach it"):
        calibrate_lab(folder)
    cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    shot = read_raw(lab["root"] / "lab" / "streak.png", manifest.camera, name="raw")
    io.write_png(tmp_path / "clipped.png", np.minimum(shot * 3, top).astype(np.uint16))
    said = []
    lab_measurement(tmp_path / "clipped.png", cal, log=said.append)
    assert any("at the ADC's top" in line for line in said)
    said.clear()
    lab_measurement(lab["root"] / "lab" / "streak.png", cal, log=said.append)
    assert said == []  # the exported shot is neither
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "stack.tif", np.stack([shot, shot]).astype(np.uint16), extension=".tiff")
    lab_measurement(tmp_path / "stack.tif", cal, log=said.append)
    assert said == ["raw: the mean of its 2 frames"]


def test_dark_frames_brighter_than_the_frames_own_dark_level_are_refused(lab, tmp_path):
    """A dark 100 DN too bright passed (only one above the shot's median was caught): a fifth of the
    shot's pixels then sat 100 DN below zero (-0.8 dB), and its captures -0.44 dB."""
    import imageio.v3 as iio

    from optics_sim.lab.files import read_raw

    cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    assert 0 < cal.dark_noise_dn < 20
    manifest = read_manifest(lab["root"] / "lab")
    darks = read_raw(lab["root"] / "lab" / "dark" / "dark.tif", manifest.camera, name="dark")
    iio.imwrite(tmp_path / "bright.tif", (darks + 100).astype(np.uint16), extension=".tiff")
    with pytest.raises(ParameterError, match=r"dark=.*bright.tif.*5th percentile is -\d+.* DN, below what their noise"):
        lab_measurement(lab["root"] / "lab" / "streak.png", cal, dark=[tmp_path / "bright.tif"])
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    iio.imwrite(folder / "dark" / "dark.tif", (darks + 100).astype(np.uint16), extension=".tiff")
    with pytest.raises(ParameterError, match=r"capture=.*dark frames at its own dark level"):
        calibrate_lab(folder)


def test_darks_that_are_the_shot_or_hold_light_are_refused_and_a_shot_at_another_exposure(lab, tmp_path):
    """--dark streak.png gave 9 dB, a half-power shot as the dark 14 dB, a shot of twice the exposure
    9 dB, each without a word."""
    import imageio.v3 as iio

    from optics_sim.lab.files import read_raw

    cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    folder = lab["root"] / "lab"
    with pytest.raises(ParameterError, match=r"dark=.*streak.png.*this is the shot streak.png"):
        lab_measurement(folder / "streak.png", cal, dark=[folder / "streak.png"])
    manifest = read_manifest(folder)
    shot = read_raw(folder / "streak.png", manifest.camera, name="raw").astype(np.float64)
    half = (cal.dark_dn + 0.5 * (shot - cal.dark_dn)).round().astype(np.uint16)
    iio.imwrite(tmp_path / "half.tif", half, extension=".tiff")
    with pytest.raises(ParameterError, match=r"dark=.*half.tif.*of their pixels stand more than 10 times"):
        lab_measurement(folder / "streak.png", cal, dark=[tmp_path / "half.tif"])
    other = tmp_path / "lab"
    shutil.copytree(folder, other)
    write_manifest(other, dataclasses.replace(manifest, camera=dataclasses.replace(
        manifest.camera, exposure_s=2 * manifest.camera.exposure_s)))
    with pytest.raises(ParameterError, match=r"calibration=.*exposure_s.*lab.toml records camera.exposure_s"):
        check_shot(other / "streak.png", load_mask(folder / "patterns" / "mask.png"), cal, None)


@pytest.mark.parametrize("field, value", [("frame_period_s", 2e-4), ("pitch_um", 5.4)])
def test_a_shot_through_another_dmd_record_than_the_calibrations_is_refused(lab, tmp_path, field, value):
    """The calibration recorded no DMD: a shot at half the pattern rate (another sweep per frame)
    reconstructed without a word."""
    cal = load_calibration(lab["root"] / "cal" / "calibration.npz")
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    assert cal.dmd == dataclasses.asdict(manifest.dmd)
    check_shot(folder / "streak.png", load_mask(folder / "patterns" / "mask.png"), cal, None)
    write_manifest(folder, dataclasses.replace(manifest, dmd=dataclasses.replace(manifest.dmd, **{field: value})))
    with pytest.raises(ParameterError, match=rf"calibration='dmd.{field} = .*lab.toml records dmd.{field} = "):
        check_shot(folder / "streak.png", load_mask(folder / "patterns" / "mask.png"), cal, None)


def test_a_shot_in_a_subfolder_keeps_its_record_without_the_calibration_files(lab, tmp_path):
    """A shot kept in shots/ lost its lab.toml record (its LED power taken as 1: 14.2 instead of 19.7 dB
    at half power); reconstructing also needed every calibration capture still in the folder."""
    root, config = lab["root"], lab["config"]
    folder = tmp_path / "lab"
    shutil.copytree(root / "lab", folder)
    (folder / "shots").mkdir()
    (folder / "streak.png").rename(folder / "shots" / "streak.png")
    manifest = read_manifest(folder, check_files=False)
    shot = dataclasses.replace(manifest.shots[0], file="shots/streak.png")
    write_manifest(folder, dataclasses.replace(manifest, shots=(shot,)))
    shutil.rmtree(folder / "captures")
    logs = []
    reconstruct_command(folder / "shots" / "streak.png", None, tmp_path / "rec",
                        calibration=root / "cal" / "calibration.npz", recon=ReconConfig(config.recon.method, {}),
                        log=logs.append)
    np.testing.assert_array_equal(_reconstruction(tmp_path / "rec"), _reconstruction(root / "rec"))
    assert not any("lists no shot" in line for line in logs)
    # what lab.toml gave the shot is recorded, with the file that gave it
    saved = json.loads((tmp_path / "rec" / "metrics.json").read_text())
    assert saved["inputs"]["lab_toml"]["path"] == str((folder / "lab.toml").resolve())
    assert saved["led_relative_power"] == manifest.shots[0].led_relative_power
    shutil.copy(folder / "shots" / "streak.png", folder / "shots" / "other.png")
    reconstruct_command(folder / "shots" / "other.png", folder / "patterns" / "mask.png", tmp_path / "rec2",
                        calibration=root / "cal" / "calibration.npz", recon=ReconConfig(config.recon.method, {}),
                        log=logs.append)
    assert any(line.startswith(f"raw: the lab.toml of {folder.resolve()} lists no shot other.png") for line in logs)


def test_a_lit_frame_among_the_darks_is_refused(lab, tmp_path):
    """An open capture or the streak shot listed as a dark frame passed (the dark level check
    looks at the frames corrected by the darks' mean, which one lit frame among many hardly moves)."""
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    write_manifest(folder, dataclasses.replace(manifest, dark=(*manifest.dark, "streak.png")))
    with pytest.raises(ParameterError, match=r"dark=.*streak.png.*frames with the LED off.*1 of the"):
        calibrate_lab(folder, log=lambda *_: None)


def test_an_entry_listed_twice_is_refused(lab, tmp_path):
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    toml = (folder / "lab.toml").read_text()

    def block(table):
        start = toml.index(f"[[{table}]]")
        end = toml.find("\n[", start + 1)
        return toml[start: None if end < 0 else end]

    spelled = block("shots").replace('file = "streak.png"', 'file = "./streak.png"')
    for extra, name in ((block("captures"), "captures[3]"), (block("shots"), "shots[1].file"),
                        (spelled, "shots[1].file")):  # the same file spelled otherwise: 9.3 dB at half power
        (folder / "lab.toml").write_text(toml + "\n" + extra + "\n")
        with pytest.raises(ParameterError, match="one entry per") as info:
            read_manifest(folder)
        assert info.value.name == name


def test_wrong_design_values_and_captures_are_named(lab, tmp_path):
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    # the fit measured the right 1.317 and was refused as "calibration"
    write_manifest(folder, dataclasses.replace(manifest, design=dataclasses.replace(manifest.design,
                                                                                    magnification_px=1.0)))
    with pytest.raises(ParameterError, match=r"design.magnification_px=1.0 .*dots measure \(1.31"):
        calibrate_lab(folder, log=lambda *_: None)
    # frame T - 1's dots taken at frame 0 were blamed on design.sweep_px_per_frame
    first = next(c for c in manifest.captures if c.kind == "dots" and c.frame == 0)
    captures = tuple(dataclasses.replace(c, files=first.files) if c.kind == "dots" and c.frame > 0 else c
                     for c in manifest.captures)
    write_manifest(folder, dataclasses.replace(manifest, captures=captures))
    with pytest.raises(ParameterError, match=r"captures='dots at frame 7'.*these sit where frame 0's do"):
        calibrate_lab(folder, log=lambda *_: None)


def test_an_rgb_image_is_not_read_as_a_stack_of_frames(tmp_path):
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "rgb.tif", np.zeros((40, 48, 3), np.uint16), plugin="tifffile")
    with pytest.raises(ParameterError, match="not an RGB image of 40 x 48 pixels and 3 channels"):
        read_raw(tmp_path / "rgb.tif", CAMERA)


def test_a_clipped_pixel_flat_is_refused(lab, tmp_path):
    import imageio.v3 as iio

    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    path = folder / read_manifest(folder).pixel_flat[0]
    stack = iio.imread(path, index=None, plugin="tifffile")
    iio.imwrite(path, np.minimum(stack.astype(np.int64) * 4, 4095).astype(stack.dtype), plugin="tifffile")
    with pytest.raises(ParameterError, match=r"pixel flat=.*frames below the ADC's top \(4095 DN\)"):
        calibrate_lab(folder, log=lambda *_: None)


def test_a_mask_array_of_8_bit_values_is_refused(tmp_path):
    """A 0/255 .npy read as transmissions scaled the reconstruction down 255 times (9 dB, silently)."""
    mask = (np.random.default_rng(0).random((16, 16)) < 0.3).astype(np.float32)
    np.save(tmp_path / "mask.npy", 255 * mask)
    with pytest.raises(ParameterError, match=r"mask=.*transmissions in \[0, 1\] \(this one spans \[0, 255\]"):
        load_mask(tmp_path / "mask.npy")
    np.save(tmp_path / "mask.npy", mask)
    np.testing.assert_array_equal(load_mask(tmp_path / "mask.npy"), mask)


def test_a_capture_that_would_go_unused_is_refused_or_noted(lab, tmp_path):
    """An open capture from a later frame was read and never used: refused by name before any
    file is read; a dots capture between frame 0 and T - 1 is neither read nor used, with a note."""
    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    k = next(i for i, c in enumerate(manifest.captures) if c.kind == "open")
    d = next(i for i, c in enumerate(manifest.captures) if c.kind == "dots" and c.frame == 0)
    captures = list(manifest.captures)
    captures[k] = dataclasses.replace(captures[k], frame=3, frames=1)
    write_manifest(folder, dataclasses.replace(manifest, captures=tuple(captures)))
    for name in manifest.captures[k].files:
        (folder / name).write_bytes(b"not an image: the manifest is refused first")
    with pytest.raises(ParameterError, match="0 for the 'open' capture") as info:
        calibrate_lab(folder)
    assert info.value.name == f"lab.toml captures[{k}].frame"
    for name in manifest.captures[k].files:
        shutil.copy(lab["root"] / "lab" / name, folder / name)
    (folder / "unused.png").write_bytes(b"not an image: never read")
    middle = dataclasses.replace(manifest.captures[d], frame=3, files=("unused.png",))
    write_manifest(folder, dataclasses.replace(manifest, captures=(*manifest.captures, middle)))
    notes = []
    calibrate_lab(folder, log=notes.append)
    assert any("dots captures at frames [3] are not used, nor read" in note for note in notes)


def test_the_open_captures_span_is_one_frame_or_the_exposure(lab, tmp_path, monkeypatch):
    """The export's flat is swept over all T = 8 frames; a span of 3 is refused by name before any
    file is read, a dots capture over 2 frames too, and a lab.toml without ``frames`` (written before
    it existed) reads as one frame window and is calibrated as one."""
    from optics_sim.lab.manifest import CaptureSet

    folder = tmp_path / "lab"
    shutil.copytree(lab["root"] / "lab", folder)
    manifest = read_manifest(folder)
    k = next(i for i, c in enumerate(manifest.captures) if c.kind == "open")
    assert manifest.captures[k].frames == 8
    captures = list(manifest.captures)
    captures[k] = dataclasses.replace(captures[k], frames=3)
    write_manifest(folder, dataclasses.replace(manifest, captures=tuple(captures)))
    for name in manifest.captures[k].files:
        (folder / name).write_bytes(b"not an image: the span is refused first")
    with pytest.raises(ParameterError, match=r"1, or T = 8") as info:
        calibrate_lab(folder)
    assert info.value.name == f"lab.toml captures[{k}].frames"
    with pytest.raises(ParameterError, match="1 for a 'dots' capture") as info:
        CaptureSet(kind="dots", pattern="p.png", frame=0, files=("a.png",), led_relative_power=1.0, frames=2)
    assert info.value.name == "captures.frames"
    toml = (folder / "lab.toml").read_text()
    (folder / "lab.toml").write_text(re.sub(r"\nframes = \d+\n", "\n", toml))
    assert all(c.frames == 1 for c in read_manifest(folder, check_files=False).captures)
    for name in manifest.captures[k].files:
        shutil.copy(lab["root"] / "lab" / name, folder / name)
    spans = []

    def recorded(*args, flat_frames, **kwargs):
        spans.append(flat_frames)
        raise RuntimeError("recorded")

    import optics_sim.lab.calibrate as lab_calibrate

    monkeypatch.setattr(lab_calibrate, "calibrate", recorded)
    with pytest.raises(RuntimeError, match="recorded"):
        calibrate_lab(folder)
    assert spans == [1]
