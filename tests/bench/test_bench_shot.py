"""The bench model end to end: render -> sensor -> calibration -> operator (small, draft renders)."""

import dataclasses

import numpy as np
import pytest

from optics_sim.bench import BenchSetup, CameraConfig, effective_setup, nominal_geometry, take_shot
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.optics.analysis import galvo_shear_mm_per_rad, spot
from optics_sim.optics.bench import BenchConfig, build_layout
from optics_sim.optics.dmd import DMDConfig
from optics_sim.optics.tracer import cached_tracer
from optics_sim.render.config import RenderConfig
from optics_sim.sensor import SensorConfig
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
