"""The bench's derived settings: computed from one source, stored once, contradictions refused."""

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from optics_sim.bench import QUALITIES, effective_setup
from optics_sim.cli import main
from optics_sim.config import dump_toml, replace_dotted
from optics_sim.optics.bench import build_layout
from optics_sim.run.config import RunConfig
from physics import ParameterError

SMALL = RunConfig(scene=dataclasses.replace(RunConfig().scene, rows=32, cols=40))
DERIVED = ("exposure.n_frames", "bench.dmd.rows", "bench.dmd.cols", "bench.galvo.span_rad", "bench.galvo.duration_s",
           "bench.galvo.start_s", "bench.roi_rows", "bench.roi_cols", "bench.sensor_pitch_um", "bench.sensor_rows",
           "bench.sensor_cols", "render.spp", "render.rays_per_mirror")


def _effective(config: RunConfig):
    return effective_setup(config.bench_setup, (config.scene.rows, config.scene.cols), config.mask.T)


def test_a_saved_configuration_holds_no_derived_setting():
    saved = tomllib.loads(dump_toml(SMALL))
    for name in DERIVED:
        *tables, key = name.split(".")
        table = saved
        for part in tables:
            table = table[part]
        assert key not in table, name
    assert "rows" in saved["scene"] and "T" in saved["mask"] and "pitch_um" in saved["sensor"]


def test_the_blur_across_the_field_follows_the_method_unless_set():
    """camera.field_psf unset: the measured kernels for GAP-TV (it gains 0.5-1.2 dB with them on
    bench shots), the median Gaussian for the others; set, it stands for every method, and the
    saved configuration keeps it unset."""
    for method, expected in (("gaptv", True), ("nni", False), ("auto", False), ("inr-physics", False)):
        config = replace_dotted(SMALL, "recon.method", method)
        assert config.bench_setup.camera.field_psf is expected
        for value in (True, False):
            assert replace_dotted(config, "camera.field_psf", value).bench_setup.camera.field_psf is value
    assert "field_psf" not in tomllib.loads(dump_toml(SMALL))["camera"]


def test_derived_settings_follow_their_sources():
    config = replace_dotted(replace_dotted(SMALL, "mask.T", 12), "sensor.pitch_um", 6.0)
    setup = _effective(config)
    assert setup.bench.dmd.shape == (32, 40)
    assert setup.exposure.n_frames == 12
    assert setup.bench.sensor_pitch_um == 6.0
    assert (setup.bench.sensor_rows, setup.bench.sensor_cols) == (2048, 2048)
    assert setup.bench.galvo.duration_s == pytest.approx(12 / setup.exposure.frame_rate_hz)
    assert setup.render.spp == QUALITIES["default"]["spp"]
    assert setup.render.rays_per_mirror == QUALITIES["default"]["rays_per_mirror"]
    assert _effective(replace_dotted(config, "camera.quality", "draft")).render.spp == QUALITIES["draft"]["spp"]
    # An explicit budget overrides the quality; an explicit value equal to the derived one is accepted.
    assert _effective(replace_dotted(config, "render.spp", 25)).render.spp == 25
    assert _effective(replace_dotted(config, "exposure.n_frames", 12)) == setup
    # Twice the shear per frame: twice the sweep, a longer streak.
    fast = _effective(replace_dotted(config, "camera.shear_dmd_px_per_frame", 2.0))
    assert fast.bench.galvo.span_rad == pytest.approx(2 * setup.bench.galvo.span_rad)
    assert fast.bench.roi_cols > setup.bench.roi_cols and fast.bench.roi_rows == setup.bench.roi_rows
    # "auto" sub-steps become the count used, 0.25 px of image motion each (6 for 1.31 px per frame)
    auto = _effective(replace_dotted(config, "exposure.substeps", "auto"))
    shear_px = abs(build_layout(auto.bench).magnification_px)
    assert auto.exposure.substeps == math.ceil(shear_px / 0.25) and isinstance(auto.exposure.substeps, int)


@pytest.mark.parametrize(
    ("key", "value", "source"),
    [
        ("bench.dmd.rows", 100, "scene.rows"),
        ("exposure.n_frames", 16, "mask.T"),
        ("bench.sensor_pitch_um", 6.0, "sensor.pitch_um"),
        ("bench.sensor_cols", 1024, "sensor.array_cols_px"),
        ("bench.galvo.span_rad", 0.01, "camera.shear_dmd_px_per_frame"),
        ("bench.galvo.duration_s", 1e-3, "exposure"),
        ("bench.roi_cols", 50, "camera.margin_px"),
    ],
)
def test_a_contradicting_derived_setting_names_both(tmp_path, capsys, key, value, source):
    with pytest.raises(ParameterError) as err:
        _effective(replace_dotted(SMALL, key, value))
    assert err.value.name == key and source in str(err.value)
    out = tmp_path / "run"
    assert main(["run", "--size", "32x40", "--set", f"{key}={value}", "--out", str(out)]) == 2
    message = capsys.readouterr().err
    assert key in message and source in message and len(message.strip().splitlines()) == 1
    assert not out.exists()


def test_a_late_galvo_shifts_a_linear_sweep_and_tilts_a_sinusoidal_one():
    """A trigger delay between the camera and the galvo could not be set (start_s had to be the
    exposure's): a galvo-timing study had nothing to vary."""
    config = replace_dotted(SMALL, "mask.T", 8)
    period = _effective(config).exposure.frame_period_s
    for drive in ("linear", "sinusoidal"):
        base = replace_dotted(config, "bench.galvo.drive", drive)
        on_time, late = (_effective(replace_dotted(base, "bench.galvo.delay_s", d)).bench.galvo for d in (0.0,
                                                                                                           period))
        assert late.start_s == pytest.approx(on_time.start_s + period)
        steps = [np.diff(g.angle_at(on_time.start_s + period * np.arange(9))) for g in (on_time, late)]
        if drive == "linear":  # the same steps, later: the streak shifts, which the calibration measures
            np.testing.assert_allclose(steps[1], steps[0], rtol=1e-9)
        else:  # the exposure off the sine's centre: slower steps at its start (nearer the turn) than at its end
            np.testing.assert_allclose(steps[0], steps[0][::-1], rtol=1e-9)
            assert steps[1][0] < 0.95 * steps[1][-1]
    with pytest.raises(ParameterError, match=r"^bench.galvo.delay_s=.*camera.margin_px = 6 px"):
        _effective(replace_dotted(config, "bench.galvo.delay_s", 6 * period))


@pytest.mark.parametrize(("start", "end"), [(3e-4, None), (0.0, 1e-4)])
def test_an_exposure_the_calibration_cannot_follow_is_refused_before_any_render(start, end):
    """Starting late in a 4-frame animation (or ending early), its calibration's captures of the first
    and last frames lay beyond the sweep, and every point of a study failed at run time."""
    config = replace_dotted(replace_dotted(SMALL, "mask.T", 4), "exposure.exposure_start_s", start)
    config = replace_dotted(config, "exposure.exposure_end_s", end)
    name = "exposure.exposure_start_s" if start else "exposure.exposure_end_s"
    with pytest.raises(ParameterError, match=f"{name}=.*calibration can follow"):
        effective_setup(config.bench_setup, (32, 40), 4, validate_only=True)
    fine = replace_dotted(replace_dotted(SMALL, "mask.T", 4), "exposure.exposure_start_s", 1e-4)
    assert effective_setup(fine.bench_setup, (32, 40), 4, validate_only=True).bench.galvo.start_s == 1e-4
