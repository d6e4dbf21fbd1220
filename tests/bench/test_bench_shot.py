"""The bench model end to end: render -> sensor -> calibration -> operator (small, draft renders)."""

import dataclasses

import numpy as np
import pytest

from optics_sim.bench import BenchSetup, CameraConfig, effective_setup, nominal_geometry, take_shot
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.exposure import ExposureConfig
from optics_sim.optics.analysis import galvo_shear_mm_per_rad, spot
from optics_sim.optics.bench import BenchConfig, build_layout
from optics_sim.optics.dmd import DMDConfig
from optics_sim.optics.tracer import cached_tracer
from optics_sim.render.config import RenderConfig
from optics_sim.sensor import SensorConfig
from physics._validate import ParameterError
from scenes import load_scene

QUIET = SensorConfig(read_noise_e=0.0, prnu_rms=0.0, dsnu_rms_e_per_s=0.0, dark_current_e_per_s=0.0)


def _setup(*, ideal: bool, rays: int, sensor=QUIET, **bench):
    return BenchSetup(
        bench=BenchConfig(ideal=ideal, **bench),
        render=RenderConfig(rays_per_mirror=rays, diffraction=False),
        sensor=sensor,
        camera=CameraConfig(signal_e=12000.0),
    )


def _integer_ratio_case(rays: int, T: int = 4, shape=(24, 24)):
    """Ideal optics with the sensor pitch = the DMD pixel's image: one DMD pixel per sensor
    pixel, shear 1 px per frame. Returns the setup, a moving-disc video and an SPCA."""
    pitch = abs(build_layout(BenchConfig(ideal=True)).magnification) * 10.8
    setup = _setup(ideal=True, rays=rays, sensor=dataclasses.replace(QUIET, pitch_um=pitch),
                   dmd=DMDConfig(layout="square", fill_factor=1.0))
    return setup, load_scene("moving_disc", size=shape, frames=T), make_mask(MaskConfig("spca", T), shape).mask


def test_ideal_optics_integer_ratio_recovers_equation_one_samples():
    setup, video, mask = _integer_ratio_case(rays=1024)
    shot = take_shot(setup, video, mask, seed=0, log=lambda *_: None)
    assert shot.calibration.magnification_px == pytest.approx(1.0, rel=5e-3)
    samples = shot.operator.expand(shot.measurement, iterations=100)
    err = samples.values[samples.known] - video[samples.known]
    # Monte Carlo noise of 144 spp plus shot noise at 12 ke- full scale: a few percent of full scale.
    assert np.sqrt(np.mean(err**2)) < 0.05


@pytest.mark.parametrize("start_frames", [-2.0, 1.0])
def test_the_sweep_starts_with_the_exposure(start_frames):
    """An exposure that starts before or after the animation: the galvo starts with it, so the
    image of frame 0 lands where the design puts it (it started with the animation: 2 px off)."""
    setup, video, mask = _integer_ratio_case(rays=256, T=8)
    end = None if start_frames > 0 else 9e-4
    exposure = ExposureConfig(exposure_start_s=start_frames * 1e-4, exposure_end_s=end)
    setup = dataclasses.replace(setup, exposure=exposure)
    shot = take_shot(setup, video, mask, seed=0, log=lambda *_: None)
    nominal = nominal_geometry(effective_setup(setup, video.shape[1:], 8))
    assert shot.calibration.geometry.offset == pytest.approx(nominal.offset, abs=0.1)


@pytest.mark.parametrize("layout", ["diamond"])
def test_real_bench_calibration_matches_tracer_analysis(layout):
    T, shape = 8, (96, 96)  # 6 x 6 calibration dots, far enough apart for the 15 um RMS spots
    setup = _setup(ideal=False, rays=1024, dmd=DMDConfig(layout=layout))
    video = np.ones((T, *shape), np.float32)
    mask = make_mask(MaskConfig("spca", T), shape).mask
    shot = take_shot(setup, video, mask, seed=1, log=lambda *_: None)
    eff = effective_setup(setup, shape, T)
    tracer = cached_tracer(eff.bench, ideal=False)
    # The tracer's analysis: spot-centroid magnification in the actual sensor plane, and galvo shear.
    x = 0.5 * eff.bench.dmd.half_extent_mm[0]
    magnification = spot(tracer, (x, 0.0)).centroid_mm[0] / x
    expected_mag = magnification * eff.bench.dmd.pitch_um / eff.bench.sensor_pitch_um
    expected_shear = (
        galvo_shear_mm_per_rad(tracer)
        * eff.bench.galvo.speed_rad_per_s
        * eff.exposure.frame_period_s
        / eff.bench.pitch_mm
    )
    cal = shot.calibration
    assert cal.magnification_px == pytest.approx(expected_mag, rel=5e-3)
    assert cal.geometry.shear_per_frame[1] == pytest.approx(expected_shear, rel=5e-3)
    assert nominal_geometry(eff).matrix[0][0] == pytest.approx(expected_mag, rel=0.02)
    # The sweep moves the image by camera.shear_dmd_px_per_frame DMD pixels per frame, as the
    # calibration measures it (with the paraxial 2 f4 and magnification it was 0.994).
    ratio = cal.geometry.shear_per_frame[1] / cal.magnification_px
    assert ratio == pytest.approx(eff.camera.shear_dmd_px_per_frame, abs=2e-3)


def test_calibration_file_is_reused_only_for_the_same_configuration(tmp_path):
    T, shape = 4, (16, 16)
    path = tmp_path / "cal.npz"
    base = _setup(ideal=True, rays=64)
    setup = dataclasses.replace(base, camera=dataclasses.replace(base.camera, calibration_file=str(path)))
    video = np.ones((T, *shape), np.float32)
    mask = make_mask(MaskConfig("spca", T), shape).mask
    messages = []
    take_shot(setup, video, mask, seed=0, log=messages.append)
    assert path.is_file()
    take_shot(setup, video, mask, seed=1, log=messages.append)
    assert any("reused" in m for m in messages)
    other = dataclasses.replace(setup, bench=dataclasses.replace(setup.bench, defocus_um=20.0))
    take_shot(other, video, mask, seed=0, log=messages.append)
    assert any("not reused" in m and "calibration" in m for m in messages)


def test_a_new_calibration_method_refuses_old_calibration_files(tmp_path, monkeypatch):
    from optics_sim.bench import calibration

    T, shape = 4, (16, 16)
    base = _setup(ideal=True, rays=64)
    setup = dataclasses.replace(base, camera=dataclasses.replace(base.camera, calibration_file=str(tmp_path / "c.npz")))
    video = np.ones((T, *shape), np.float32)
    mask = make_mask(MaskConfig("spca", T), shape).mask
    take_shot(setup, video, mask, seed=0, log=lambda *_: None)
    monkeypatch.setattr(calibration, "METHOD_VERSION", calibration.METHOD_VERSION + 1)
    messages = []
    take_shot(setup, video, mask, seed=0, log=messages.append)
    assert any("not reused" in m for m in messages)
    assert not any(m.startswith("calibration reused") for m in messages)


def test_one_calibration_serves_scenes_of_any_brightness():
    """Each shot scales the LED to its signal level; the reused calibration must follow."""
    setup, bright, mask = _integer_ratio_case(rays=512)
    means = []
    for video in (bright, 0.4 * bright):  # the second reuses the first's cached calibration
        shot = take_shot(setup, video, mask, seed=0, log=lambda *_: None)
        samples = shot.operator.expand(shot.measurement, iterations=100)
        means.append(samples.values[samples.known].mean() / video[samples.known].mean())
    np.testing.assert_allclose(means, 1.0, rtol=0.03)


def test_a_bayer_sensor_is_white_balanced_and_costs_little():
    """The colour CMV4000: its red and blue pixels see the green LED through their filters; the
    calibration measures that response, divides it out of the measurement, and the expansion
    recovers nearly what the monochrome sensor gives (2.8 dB were lost with it left in the gain)."""
    T, shape = 6, (48, 48)
    video = load_scene("fan", size=shape, frames=T)
    mask = make_mask(MaskConfig("spca", T), shape).mask
    errors = {}
    for cfa in ("none", "GBRG"):
        setup = BenchSetup(sensor=SensorConfig(cfa=cfa), render=RenderConfig(rays_per_mirror=256))
        shot = take_shot(setup, video, mask, seed=3, log=lambda *_: None)
        samples = shot.operator.expand(shot.measurement)
        errors[cfa] = float(np.sqrt(np.mean((samples.values[samples.known] - video[samples.known]) ** 2)))
        if cfa == "none":
            assert shot.calibration.colour_response is None
        else:
            response = shot.calibration.colour_response
            assert sorted(np.unique(np.round(response, 2))) == pytest.approx([0.12, 0.30, 1.0], abs=0.02)
            lit = shot.operator.gain != 1
            # Within each channel the gain is the flat field alone: near 1.
            assert np.median(np.abs(shot.operator.gain[lit] - 1)) < 0.05
    assert errors["GBRG"] < 1.15 * errors["none"]


@pytest.mark.parametrize("mode", ["match", "add"])
def test_the_frames_photon_noise_is_the_physical_one_when_the_render_noise_is_matched(mode):
    """Photon transfer of two shots with their own render and sensor seeds: the electrons'
    variance over their mean is 1 (Poisson) with 'match', 1 plus the render's share with 'add'.
    A uniform scene lights 4 000 pixels: on a moving disc's few hundred the ratio scattered
    from 0.93 to 1.10 between seed pairs, on these from 0.98 to 1.03."""
    T, shape = 4, (48, 48)
    setup = _setup(ideal=False, rays=256, dmd=DMDConfig(layout="diamond"))
    video, mask = np.ones((T, *shape), np.float32), make_mask(MaskConfig("spca", T), shape).mask
    frames = []
    for seed in (0, 1):
        shot_setup = dataclasses.replace(
            setup, render=dataclasses.replace(setup.render, seed=seed),
            camera=dataclasses.replace(setup.camera, signal_e=2000.0, render_noise=mode, max_render_passes=64))
        shot = take_shot(shot_setup, video, mask, seed=seed, log=lambda *_: None)
        frames.append(shot.frame.electrons.astype(np.float64))
    mean = 0.5 * (frames[0] + frames[1])
    lit = mean > 0.3 * mean.max()
    transfer = np.var((frames[0] - frames[1])[lit]) / 2 / mean[lit].mean()
    noise = shot.render_noise
    if mode == "match":
        assert noise["passes"] > 2 and noise["render_variance_ratio"] <= 0.55
        assert transfer == pytest.approx(1.0, rel=0.06)
        # The operator's own error, measured on a mask frame, damps its expansion.
        assert 0.002 < shot.operator.model_error < 0.2
    else:
        # One pass: the rays' own estimate, which their stratification makes a little high.
        ratio = noise["render_variance_ratio"]
        assert noise["passes"] == 1 and ratio > 4
        assert 1.0 + 0.7 * ratio < transfer < 1.0 + 1.05 * ratio
        assert shot.operator.model_error == 0.0


def test_the_calibrated_gain_keeps_the_sensors_prnu():
    """The captures go through the sensor's pixels: the gain holds their PRNU pixel by pixel,
    which the flat field's smoothing alone would average away."""
    from scipy import ndimage

    from optics_sim.bench.calibration import calibrate
    from optics_sim.bench.camera import BenchCamera

    T, shape = 4, (48, 48)
    setup = BenchSetup(render=RenderConfig(rays_per_mirror=256), sensor=SensorConfig(prnu_rms=0.02))
    video, mask = load_scene("fan", size=shape, frames=T), make_mask(MaskConfig("spca", T), shape).mask
    shot = take_shot(setup, video, mask, seed=0, log=lambda *_: None)
    gain = shot.calibration.gain.astype(np.float64)
    prnu = BenchCamera(shot.setup).sensor.prnu_gain(gain.shape)
    lit = ndimage.binary_erosion(gain > 0.5, iterations=6)
    fine = gain / ndimage.uniform_filter(gain, 9)
    assert np.corrcoef(fine[lit], prnu[lit])[0, 1] > 0.8

    def capture(*_):
        raise AssertionError("no capture before the arguments are checked")

    with pytest.raises(ParameterError, match="pixel_response"):
        calibrate(capture, dmd_shape=shape, T=T, sensor_shape=gain.shape, frame_period_s=1.0, t0_s=0.0,
                  nominal=shot.calibration.geometry, config_hash="x", pixel_response=np.ones((3, 3)))


@pytest.mark.parametrize(
    ("name", "video", "mask"),
    [
        ("mask", np.full((4, 16, 16), 0.5), np.zeros((16, 16))),
        ("video", np.zeros((4, 16, 16)), np.ones((16, 16))),
        ("video", np.full((4, 16, 16), 3.0), np.ones((16, 16))),
        ("mask", np.full((4, 16, 16), 0.5), np.full((16, 16), -1.0)),
        ("mask", np.full((4, 16, 16), 0.5), np.ones((16, 14))),
        ("video", np.full((4, 16, 16), np.nan), np.ones((16, 16))),
        ("video", np.full((16, 16), 0.5), np.ones((16, 16))),
    ],
    ids=["closed mask", "dark scene", "video above 1", "negative mask", "shapes", "NaN", "one frame 2-D"],
)
def test_a_shot_refuses_what_the_dmd_cannot_show_by_name_before_rendering(name, video, mask):
    with pytest.raises(ParameterError) as err:
        take_shot(BenchSetup(), video, mask, seed=0, log=lambda _: None)
    assert err.value.name == name


def test_a_small_region_names_the_dot_spacing_it_has_room_for():
    """camera.dot_spacing = 24 and 16 gave the same calibration at 48 x 48 (12 mirrors apart),
    and its record said 24 or 16."""
    from optics_sim.bench.calibration import calibration_dots, dot_spacing_in

    for asked in (16, 24):
        setup = effective_setup(dataclasses.replace(_setup(ideal=True, rays=64), camera=CameraConfig(
            signal_e=12000.0, dot_spacing=asked)), (48, 48), 4)
        assert dot_spacing_in(setup) == 12
        np.testing.assert_array_equal(calibration_dots(setup), calibration_dots(setup, 12))
    assert dot_spacing_in(effective_setup(_setup(ideal=True, rays=64), (256, 256), 4)) == CameraConfig().dot_spacing


def test_crowded_dots_are_spread_at_a_glance(monkeypatch):
    """Dots 4 mirrors apart (5 px, 2 px blurs) fill their windows: a glance at one cheap render
    shows them further apart before any calibration capture is taken of them."""
    from optics_sim.bench import BenchCamera
    from optics_sim.bench.calibration import DOT_BUDGET_FACTOR, calibrate_camera, calibration_dots

    setup = dataclasses.replace(_setup(ideal=False, rays=64), camera=CameraConfig(signal_e=12000.0, dot_spacing=4))
    setup = effective_setup(setup, (96, 96), 4)
    camera = BenchCamera(setup)
    budgets = []
    render = camera.exposure_image
    monkeypatch.setattr(camera, "exposure_image",
                        lambda pattern, *a, **k: budgets.append((int(pattern.sum()), k.get("budget"))) or render(
                            pattern, *a, **k))
    logs = []
    calibration = calibrate_camera(camera, "test", log=logs.append)
    assert "a glance at dots 4 mirrors apart" in logs[0] and calibration.dot_spacing >= 8
    crowded = int(calibration_dots(setup, 4).sum())
    assert (crowded, None) in budgets and (crowded, 64 * DOT_BUDGET_FACTOR) not in budgets
    assert calibration.residual_px < 0.2


def test_the_mask_frame_error_is_of_the_operator_it_is_given():
    """Cached per operator: a blurrier operator of the same calibration and mask is measured
    again (it was keyed on the setup's operator options, so it got the first one's error)."""
    from optics_sim.bench import BenchCamera
    from optics_sim.bench.calibration import calibration_for
    from optics_sim.bench.shot import mask_frame_error

    setup = effective_setup(_setup(ideal=False, rays=64), (32, 32), 4)
    camera = BenchCamera(setup)
    calibration = calibration_for(camera, log=lambda *_: None)
    mask = make_mask(MaskConfig("spca", 4), (32, 32)).mask
    blurrier = dataclasses.replace(calibration, geometry=dataclasses.replace(
        calibration.geometry, psf_sigma_px=2 * calibration.geometry.psf_sigma_px))
    errors = [mask_frame_error(camera, c, c.operator(mask), mask, passes=2) for c in (calibration, blurrier)]
    assert errors[1] > 1.5 * errors[0]
    assert mask_frame_error(camera, calibration, calibration.operator(mask), mask, passes=2) == errors[0]


def test_a_run_reports_its_led_scale_and_its_saturated_pixels(tmp_path):
    from optics_sim.config import replace_dotted
    from optics_sim.run.config import RunConfig
    from optics_sim.run.pipeline import run

    config = RunConfig()
    for key, value in {"scene.rows": 24, "scene.cols": 24, "mask.T": 4, "camera.quality": "draft",
                       "camera.signal_e": 20000.0}.items():
        config = replace_dotted(config, key, value)
    logs = []
    metrics = run(config, log=logs.append)
    assert 0 < metrics["exposure"]["led_scale"] < 1 and metrics["exposure"]["saturated_fraction"] > 0.01
    assert any("pixels at the full well" in line for line in logs)
    # the settings the bench derived, which the configuration leaves None
    derived = metrics["derived"]
    assert (derived["bench.dmd.rows"], derived["exposure.n_frames"]) == (24, 4)
    assert derived["bench.galvo.span_rad"] > 0 and derived["bench.roi_cols"] > derived["bench.roi_rows"]
    # and the still photograph's scores, and a line where the reconstruction is below them
    still = metrics["still"]
    below = metrics["psnr_db"] < still["psnr_db"] or metrics["ssim"] < still["ssim"]
    assert still["psnr_db"] > 0 and any("below a still photograph" in line for line in logs) == below
    # the default black level holds the read noise; at 16 bits the same 40 DN is 0.6 sigma of it
    assert metrics["exposure"]["black_clipped_fraction"] == 0.0
    logs = []
    deep = run(replace_dotted(config, "sensor.adc_bits", 16), log=logs.append)
    assert deep["exposure"]["black_clipped_fraction"] > 0.05
    assert any("at 0 DN" in line and "sensor.offset_dn = 40 DN at adc_bits = 16" in line for line in logs)


def test_a_run_at_signal_e_0_says_the_leds_radiometry_sets_the_signal():
    """0 is not a signal level (it keeps the LED's own power); a study axis from 0 read it as one."""
    from optics_sim.config import replace_dotted
    from optics_sim.run.config import RunConfig
    from optics_sim.run.pipeline import run

    config = RunConfig()
    for key, value in {"scene.rows": 24, "scene.cols": 24, "mask.T": 4, "camera.quality": "draft",
                       "camera.signal_e": 0.0}.items():
        config = replace_dotted(config, key, value)
    logs = []
    run(config, log=logs.append)
    assert any(line.startswith("camera.signal_e = 0: the LED's own radiometry") for line in logs)


def test_a_jitter_drawn_anew_for_the_calibration_is_not_absorbed_by_it():
    """The calibration's captures are other sweeps than the shot's: with a jitter that does not
    repeat they see another draw of it, and the calibrated model fits the shot worse than one
    calibrated on the shot's own jitter (which the captures saw before, always)."""
    setup, video, mask = _integer_ratio_case(rays=1024)
    span = effective_setup(setup, video.shape[1:], video.shape[0]).bench.galvo.span_rad
    misfit, geometry = {}, {}
    for repeats in (True, False):
        galvo = dataclasses.replace(setup.bench.galvo, jitter_rad=0.5 * span / video.shape[0], jitter_seed=4,
                                    jitter_repeats=repeats, jitter_max_hz=5e3)
        shot = take_shot(dataclasses.replace(setup, bench=dataclasses.replace(setup.bench, galvo=galvo)), video, mask,
                         seed=0, log=lambda *_: None)
        y = shot.measurement
        misfit[repeats] = np.linalg.norm(shot.operator.forward(video) - y) / np.linalg.norm(y)
        geometry[repeats] = np.r_[shot.calibration.geometry.offset, shot.calibration.geometry.shear_per_frame]
    assert np.abs(geometry[True] - geometry[False]).max() > 0.02
    assert misfit[False] > 1.1 * misfit[True]


def test_a_mask_frame_is_another_sweep_than_the_shot():
    """A mask frame is taken apart from the shot: with a jitter drawn anew for each sweep it
    sees another draw (the shot's own before), with a repeating one the shot's."""
    from optics_sim.bench.camera import BenchCamera
    from optics_sim.bench.shot import mask_frame_electrons

    setup, video, mask = _integer_ratio_case(rays=256)
    span = effective_setup(setup, video.shape[1:], video.shape[0]).bench.galvo.span_rad
    frames = {}
    for repeats in (True, False):
        galvo = dataclasses.replace(setup.bench.galvo, jitter_rad=0.5 * span / video.shape[0], jitter_seed=4,
                                    jitter_repeats=repeats, jitter_max_hz=5e3)
        jittered = dataclasses.replace(setup, bench=dataclasses.replace(setup.bench, galvo=galvo))
        camera = BenchCamera(effective_setup(jittered, video.shape[1:], video.shape[0]))
        assert (camera.other_sweep(2) is camera) == repeats
        frames[repeats] = mask_frame_electrons(camera, mask, passes=1)[1]
    assert np.abs(frames[True] - frames[False]).max() > 0.05 * frames[True].max()
    assert BenchCamera(effective_setup(setup, video.shape[1:], video.shape[0])).other_sweep(2).setup.bench.galvo \
        == effective_setup(setup, video.shape[1:], video.shape[0]).bench.galvo


def test_a_bayer_shots_signal_level_is_its_green_pixels():
    """camera.signal_e is the green pixels' level: chosen on the smoothed mosaic, the weak red and
    blue pixels pulled the brightest down and the LED up 1.58-fold."""
    from optics_sim.sensor import Sensor, sensor_preset

    setup = dataclasses.replace(_setup(ideal=True, rays=256, sensor=sensor_preset("cmv4000-colour")),
                                camera=CameraConfig(signal_e=6000.0, quality="draft"))
    T, shape = 4, (32, 32)
    shot = take_shot(setup, np.ones((T, *shape), np.float32), make_mask(MaskConfig("spca", T), shape).mask,
                     seed=0, log=lambda *_: None)
    green = Sensor(shot.setup.sensor).channel_map(shot.frame.electrons.shape) == 1
    values = np.sort(shot.frame.electrons[green].astype(float))
    top = values[-max(1, round(0.01 * green.size)):]  # the brightest 1 % of the frame's pixel count
    assert top.mean() == pytest.approx(6000.0, rel=0.15)
