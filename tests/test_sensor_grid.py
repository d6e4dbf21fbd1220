import dataclasses
import functools

import numpy as np
import pytest
import torch
from operator_cases import FIELD_BLUR, KERNEL_BLUR, MISMATCH, ring_kernels
from scipy import ndimage

from optics_sim.bench.calibration import (
    DISTORTION_MODELS,
    FLAT_LIT_FRACTION,
    DotsTooClose,
    calibrate,
    choose_distortion,
    distortion_model,
    load_calibration,
    save_calibration,
)
from optics_sim.bench.psf_fit import fit_kernels
from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator, frame_model_error
from physics._validate import ParameterError
from physics.sensor_grid import (
    Geometry,
    SensorGridOperator,
    blur,
    distortion_terms,
    field_weights,
    open_response,
    sigma_map,
)


def test_integer_geometry_is_equation_one():
    T = 6
    mask = make_mask(MaskConfig("spca", T), (20, 24)).mask
    # Frame k's mean position is k + 0.5 frames, so the offset -0.5 puts it on column n + k.
    geometry = Geometry(matrix=((1, 0), (0, 1)), offset=(0, -0.5), shear_per_frame=(0, 1))
    A = SensorGridOperator(mask, T, geometry, (20, 24 + T - 1), supersample=1, time_samples=1)
    x = np.random.default_rng(0).random(A.video_shape).astype(np.float32)
    np.testing.assert_allclose(A.forward(x), StreakOperator(mask, T).forward(x), atol=1e-6)


def test_adjoint_and_torch_agree():
    T = 5
    mask = make_mask(MaskConfig("random", T, seed=2), (16, 18)).mask
    A = SensorGridOperator(mask, T, MISMATCH, (30, 40))
    rng = np.random.default_rng(1)
    x = rng.random(A.video_shape).astype(np.float32)
    y = rng.random(A.measurement_shape).astype(np.float32)
    assert np.vdot(A.forward(x), y) == pytest.approx(np.vdot(x, A.adjoint(y)), rel=1e-5)
    xt = torch.tensor(x, requires_grad=True)
    yt = A.forward(xt)
    np.testing.assert_allclose(yt.detach().numpy(), A.forward(x), rtol=1e-5, atol=1e-6)
    (yt * torch.from_numpy(y)).sum().backward()
    np.testing.assert_allclose(xt.grad.numpy(), A.adjoint(y), rtol=1e-4, atol=1e-5)


def _gaussian_matrix(n: int, sigma: float) -> np.ndarray:
    """(n, n) 1-D Gaussian blur to 3 sigma, taps off the ends dropped: the blur written out."""
    radius = int(np.ceil(3 * sigma))
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps /= taps.sum()
    offset = np.arange(n)[None, :] - np.arange(n)[:, None]
    return np.where(np.abs(offset) <= radius, taps[np.clip(offset + radius, 0, 2 * radius)], 0.0)


def test_factored_blur_equals_the_explicit_matrix():
    """The blur and gain stay factors of the operator; they must equal the multiplied-out matrix."""
    import scipy.sparse as sp

    T = 3
    mask = make_mask(MaskConfig("spca", T), (10, 12)).mask
    shape = (20, 26)
    gain = np.random.default_rng(4).uniform(0.8, 1.2, shape).astype(np.float32)
    A = SensorGridOperator(mask, T, MISMATCH, shape, gain=gain)
    blur = sp.kron(_gaussian_matrix(shape[0], MISMATCH.psf_sigma_px), _gaussian_matrix(shape[1], MISMATCH.psf_sigma_px))
    explicit = sp.diags(gain.ravel()) @ blur @ A.sampling
    x = np.random.default_rng(5).random(A.video_shape).astype(np.float32)
    np.testing.assert_allclose(A.forward(x).ravel(), explicit @ x.ravel(), rtol=1e-5, atol=1e-6)


def test_a_wide_gaussian_blurs_by_fft_as_the_filters_do(monkeypatch):
    """Above FFT_BLUR_WORK the Gaussian blurs by FFT: the same matrix, its own adjoint, and
    exactly 0 where no light can arrive (GAP divides by A A^T 1), on numpy and torch."""
    import scipy.sparse as sp
    import torch

    import physics.sensor_grid as sensor_grid

    T, shape = 3, (40, 46)
    mask = np.zeros((10, 12), np.float32)
    mask[4:6, 5] = 1.0
    filters = SensorGridOperator(mask, T, MISMATCH, shape)
    monkeypatch.setattr(sensor_grid, "FFT_BLUR_WORK", 0)
    A = SensorGridOperator(mask, T, MISMATCH, shape)
    assert A.blur.gaussian is not None and filters.blur.gaussian is None
    blur = sp.kron(_gaussian_matrix(shape[0], MISMATCH.psf_sigma_px), _gaussian_matrix(shape[1], MISMATCH.psf_sigma_px))
    x = np.random.default_rng(5).random(A.video_shape).astype(np.float32)
    np.testing.assert_allclose(A.forward(x).ravel(), blur @ (A.sampling @ x.ravel()), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(A.forward(torch.from_numpy(x)).numpy(), A.forward(x), atol=1e-6)
    image = np.random.default_rng(6).random(shape).astype(np.float32)
    on_torch = A.blur._apply(torch.from_numpy(image), False)  # the path a GPU takes
    assert isinstance(on_torch, torch.Tensor) and on_torch.is_contiguous()
    np.testing.assert_allclose(on_torch.numpy(), A.blur(image), atol=1e-6)
    assert A.adjointness_error() < 1e-6
    exact = filters.row_sums_AAt()
    sums = A.row_sums_AAt()
    assert (exact == 0).sum() > 500 and np.all(sums[exact == 0] == 0)
    np.testing.assert_allclose(sums, exact, rtol=1e-4, atol=1e-7)


def test_field_dependent_blur_has_each_pixels_sigma():
    """A point's image has, at every pixel away from the edges, the variance of that pixel's
    interpolated sigma; corner regions keep their grid value, and the blur conserves light."""
    geometry = dataclasses.replace(FIELD_BLUR, psf_sigma_field_px=((0.6, 2.0), (1.2, 3.0)))
    shape = (60, 80)
    sigma = sigma_map(geometry, shape)
    assert sigma[0, 0] == pytest.approx(0.6) and sigma[-1, -1] == pytest.approx(3.0)
    assert sigma[30, 40] == pytest.approx(np.mean([0.6, 2.0, 1.2, 3.0]), rel=0.05)
    A = SensorGridOperator(np.ones((4, 4), np.float32), 1, geometry, shape)
    offsets = np.indices(shape)
    for i, j in ((12, 14), (30, 40), (45, 20), (48, 66)):
        # Row (i, j) of the blur, the weights pixel (i, j) gathers: B^T applied to a delta there.
        delta = np.zeros(shape, np.float32)
        delta[i, j] = 1.0
        weights = A.blur(delta, transpose=True)
        assert weights.sum() == pytest.approx(1.0, rel=1e-4)
        for axis, centre in enumerate((i, j)):
            variance = (weights * (offsets[axis] - centre) ** 2).sum()
            assert variance == pytest.approx(sigma[i, j] ** 2, rel=0.03), (i, j, axis)
    image = np.random.default_rng(0).random(shape).astype(np.float32)
    other = np.random.default_rng(1).random(shape).astype(np.float32)
    assert np.vdot(A.blur(image), other) == pytest.approx(np.vdot(image, A.blur(other, True)), rel=1e-5)
    assert A.blur(np.ones(shape, np.float32))[20:40, 20:60] == pytest.approx(1.0, rel=1e-5)


def test_expand_inverts_pixel_mismatch_and_blur():
    T = 8
    mask = make_mask(MaskConfig("spca", T), (32, 32)).mask
    A = SensorGridOperator(mask, T, MISMATCH, (50, 62))
    x = np.random.default_rng(3).random(A.video_shape).astype(np.float32)
    samples = A.expand(A.forward(x), iterations=200, damp=1e-5)
    err = samples.values[samples.known] - x[samples.known]
    assert np.sqrt(np.mean(err**2)) < 1e-3


@pytest.mark.parametrize("psf", [0.0, 1.0])
def test_the_automatic_damping_does_not_read_a_sharp_models_code_as_noise(psf):
    """Unblurred and multiplexed (a random mask, 1.31 sensor px per mirror), the coded
    texture read as noise damped the expansion 2.5 dB below the best damping."""
    T, H, W = 8, 32, 32
    rng = np.random.default_rng(5)
    frame = np.clip(np.add.outer(np.sin(np.linspace(0, 3, H)), np.cos(np.linspace(0, 4, W))) * 0.3 + 0.5, 0, 1)
    x = np.stack([np.roll(frame, k, 1) for k in range(T)]).astype(np.float32)
    mask = (rng.random((H, W)) > 0.5).astype(np.float32)
    geometry = Geometry(matrix=((1.31, 0), (0, 1.31)), offset=(2.0, 2.0), shear_per_frame=(0, 1.31),
                        psf_sigma_px=psf)
    A = SensorGridOperator(mask, T, geometry, (46, 57), supersample=2, time_samples=2)
    y = A.forward(x) + 0.01 * rng.standard_normal(A.measurement_shape).astype(np.float32)

    def psnr(damp):
        s = A.expand(y, damp=damp)
        return 10 * np.log10(1 / np.mean((s.values[s.known] - x[s.known]) ** 2))

    assert psnr("auto") > max(psnr(d) for d in (0.0, 0.01, 0.03, 0.1, 0.3)) - 0.1


def test_frame_changes_pair_each_pixel_known_in_consecutive_frames():
    from physics.operator import frame_changes

    known = np.zeros((3, 2, 2), bool)
    known[:, 0, 0] = True           # known in all three frames: two changes
    known[0, 1, 1] = known[2, 1, 1] = True  # frames 0 and 2 only: none
    known[1:, 0, 1] = True          # frames 1 and 2: one
    D = frame_changes(known).toarray()
    x = np.zeros(known.shape)
    x[known] = np.arange(1, known.sum() + 1) ** 2
    changes = D @ x[known]
    assert sorted(changes.tolist()) == sorted([x[1, 0, 0] - x[0, 0, 0], x[2, 0, 0] - x[1, 0, 0],
                                               x[2, 0, 1] - x[1, 0, 1]])
    assert frame_changes(np.ones((1, 2, 2), bool)).shape == (0, 4)


def test_the_expansion_damps_a_mirrors_changes_between_frames_that_the_blur_leaves_open():
    """A sweep step (1.31 px) shorter than the blur (sigma 2 px) leaves a mirror's
    consecutive voxels nearly unresolved; damping their differences (``temporal``)
    brings the samples of a slowly changing scene closer than the damping alone."""
    T, H, W = 8, 32, 32
    rng = np.random.default_rng(6)
    frame = np.clip(np.add.outer(np.sin(np.linspace(0, 3, H)), np.cos(np.linspace(0, 4, W))) * 0.3 + 0.5, 0, 1)
    x = np.stack([frame * (1 + 0.02 * k) for k in range(T)]).astype(np.float32)
    mask = make_mask(MaskConfig("spca", T), (H, W)).mask
    geometry = Geometry(matrix=((1.31, 0), (0, 1.31)), offset=(2.0, 2.0), shear_per_frame=(0, 1.31),
                        psf_sigma_px=2.0)
    A = SensorGridOperator(mask, T, geometry, (46, 57))
    y = A.forward(x) + 0.01 * rng.standard_normal(A.measurement_shape).astype(np.float32)

    def error(**options):
        s = A.expand(y, **options)
        return float(np.sqrt(np.mean((s.values[s.known] - x[s.known]) ** 2)))

    assert error(temporal="auto") < 0.8 * error()  # 0.063 against 0.085
    with pytest.raises(ParameterError, match="temporal"):
        A.expand(y, temporal=-1.0)


def test_a_models_own_error_damps_the_expansion_as_noise_would():
    """The automatic damping counts the operator's relative error as noise on the lit
    level: in quadrature with the measured noise, so an exact model keeps its old damping."""
    from physics.noise import estimate_noise, lit_pixels, misfit_level

    T = 8
    mask = make_mask(MaskConfig("spca", T), (32, 32)).mask
    rng = np.random.default_rng(4)
    x = rng.random((T, 32, 32)).astype(np.float32)
    exact = SensorGridOperator(mask, T, MISMATCH, (50, 62))
    y = exact.forward(x) + 0.002 * rng.standard_normal(exact.measurement_shape).astype(np.float32)
    assert misfit_level(y) == estimate_noise(y)
    lit = y >= 0.1 * np.percentile(y, 99)
    level = np.sqrt(np.mean(y[lit].astype(np.float64) ** 2))
    assert misfit_level(y, 0.02) == pytest.approx(np.hypot(estimate_noise(y), 0.02 * level))
    rough = SensorGridOperator(mask, T, MISMATCH, (50, 62), model_error=0.02)
    assert rough.subset(np.ones(y.shape, bool)).model_error == 0.02
    white = exact.forward(np.ones(exact.video_shape, np.float32))
    assert rough.misfit_level(y) == misfit_level(y, 0.02, where=lit_pixels(white), response=white)  # where lit
    np.testing.assert_array_equal(rough.expand(y).values, exact.expand(y, damp=rough.misfit_level(y) / 0.25).values)
    assert not np.array_equal(rough.expand(y).values, exact.expand(y).values)
    with pytest.raises(ParameterError, match="model_error"):
        SensorGridOperator(mask, T, MISMATCH, (50, 62), model_error=-0.1)


def test_frame_model_error_finds_a_models_error_beneath_the_frames_noise():
    """A mask frame of a model blurred 2.0 px, explained by one blurred 1.6 px: the error is
    the misfit of the noise-free frames, recovered from a noisy mean less its variance."""
    from physics.noise import frame_model_error

    T = 8
    mask = make_mask(MaskConfig("spca", T), (32, 32)).mask
    uniform = np.ones((T, 32, 32), np.float32)
    true = SensorGridOperator(mask, T, dataclasses.replace(MISMATCH, psf_sigma_px=2.0), (50, 62)).forward(uniform)
    model = SensorGridOperator(mask, T, dataclasses.replace(MISMATCH, psf_sigma_px=1.6), (50, 62)).forward(uniform)
    lit = model >= 0.1 * np.percentile(model, 99)
    exact = np.sqrt(np.sum((true - model)[lit] ** 2) / np.sum(true[lit] ** 2))
    assert 0.005 < exact < 0.2
    rng = np.random.default_rng(0)
    sigma = 0.05 * float(true.max())  # twice the error per lit pixel (RMS)
    noisy = true + sigma * rng.standard_normal(true.shape)
    assert frame_model_error(noisy, model, sigma**2) == pytest.approx(exact, rel=0.1)
    assert frame_model_error(noisy, model) > 1.5 * exact  # the noise alone, not discounted
    assert frame_model_error(true, true) == 0.0
    with pytest.raises(ParameterError, match="frame"):
        frame_model_error(true[:, :10], model)
    with pytest.raises(ParameterError, match="frame"):
        frame_model_error(np.zeros_like(true), model)


def test_open_response_is_the_forward_of_an_open_dmd():
    for geometry in (MISMATCH, Geometry(((1.2, 0.0), (0.0, 1.25)), (3.0, 2.0), (0.0, 1.2), distortion_k1=2e-5,
                                        centre=(20.0, 25.0))):
        A = SensorGridOperator(np.ones((24, 30), np.float32), 1, geometry, (40, 50), time_samples=3)
        np.testing.assert_allclose(open_response(geometry, (24, 30), (40, 50), time_samples=3),
                                   A.forward(np.ones(A.video_shape, np.float32)), rtol=1e-5, atol=1e-6)


def test_an_open_dmd_swept_over_frames_keeps_the_light_and_its_local_means():
    """Summed at each frame's sweep by interpolation, not sampled: its light and its 4 px local means
    are the operator's (to 0.8 % where it is lit), also where a 0.5 px blur leaves the mirror
    lattice unresolved pixel by pixel (5 % rms there)."""
    starts_off = Geometry(((1.2, 0.0), (0.0, 1.25)), (3.0, -15.0), (0.0, 3.0), psf_sigma_px=1.0)  # swept in
    backwards = Geometry(((1.2, 0.0), (0.0, 1.25)), (3.0, 50.0), (0.0, -3.0), psf_sigma_px=1.0)
    for geometry in (MISMATCH, Geometry(((1.2, 0.0), (0.0, 1.25)), (3.0, 2.0), (0.0, 1.2), distortion_k1=2e-5,
                                        centre=(20.0, 25.0), psf_sigma_px=1.0), starts_off, backwards):
        A = SensorGridOperator(np.ones((24, 30), np.float32), 5, geometry, (40, 80), time_samples=3)
        exact = A.forward(np.ones(A.video_shape, np.float32)).astype(np.float64)
        swept = open_response(geometry, (24, 30), (40, 80), frames=5, time_samples=3).astype(np.float64)
        assert swept.sum() == pytest.approx(exact.sum(), rel=1e-4)
        inner = exact > 0.9 * exact.max()
        local = ndimage.gaussian_filter(swept, 4)[inner] / ndimage.gaussian_filter(exact, 4)[inner]
        assert np.abs(local - 1).max() < 0.01


def test_smoothed_flat_field_removes_capture_noise():
    """A vignetting with 5 % per-pixel capture noise: the smoothed gain is within 1 % of a noise-free
    capture's, the raw one is not; the flat field follows the vignetting to 2 % (the synthetic
    captures' own integration, 4 x 4 x 4 point samples, moves the fitted geometry by ~0.1 px)."""
    shape, sensor_shape, T = (64, 64), (100, 120), 4
    clean = _synthetic_capture(MISMATCH, shape, sensor_shape)
    rows, cols = np.mgrid[: sensor_shape[0], : sensor_shape[1]]
    vignetting = 1.0 - 0.2 * (((rows - 50) / 60.0) ** 2 + ((cols - 60) / 70.0) ** 2)

    def gain(sigma, noise):
        rng = np.random.default_rng(4)

        def capture(pattern, t0, t1):
            image = clean(pattern, t0, t1) * vignetting
            return image * (1 + noise * rng.standard_normal(image.shape)) if np.all(pattern == 1) else image

        # unsmoothed, a flat of frame 0 (a swept flat's model is exact only in its local means)
        frames = T if sigma else 1
        cal = calibrate(capture, dmd_shape=shape, T=T, sensor_shape=sensor_shape, frame_period_s=1.0, t0_s=0.0,
                        nominal=MISMATCH, fill_factor=0.96, config_hash="abc", distortion="none",
                        flat_smoothing_px=sigma, flat_frames=frames)
        model = open_response(cal.geometry, shape, sensor_shape, frames=frames)
        return cal.gain, model > 0.9 * model.max(), model

    errors = {}
    for sigma in (0.0, 4.0):
        (noisy, inner, _), (exact, _, model) = gain(sigma, 0.05), gain(sigma, 0.0)
        errors[sigma] = np.sqrt(np.mean((noisy[inner] / exact[inner] - 1) ** 2))
    assert errors[4.0] < 0.01 < errors[0.0]
    truth = vignetting[inner] / np.median(vignetting[model > FLAT_LIT_FRACTION * model.max()])
    assert np.sqrt(np.mean((exact[inner] / truth - 1) ** 2)) < 0.02


def _synthetic_capture(truth: Geometry, shape, sensor_shape, samples: int = 4):
    def capture(pattern, t0, t1):  # frame periods of 1 s
        first, frames = int(round(t0)), int(round(t1 - t0))
        moved = truth.translated(np.multiply(truth.shear_per_frame, first))
        operator = SensorGridOperator(pattern, frames, moved, sensor_shape, supersample=samples, time_samples=samples)
        return 250.0 * operator.forward(np.ones((frames, *shape), np.float32))

    return capture


def test_a_calibration_that_found_merged_spots_is_refused():
    """Dots 1.6 px apart under a 3 px blur merge into one spot; the fit gave half the design's scale and
    the run went on with it (a 100 um sensor pitch: '0.0000 sensor px per DMD px', status ok)."""
    shape, sensor_shape = (64, 64), (40, 40)
    truth = dataclasses.replace(MISMATCH, matrix=((0.1, 0.0), (0.0, 0.1)), offset=(15.0, 15.0),
                                shear_per_frame=(0.0, 0.1), psf_sigma_px=3.0)
    with pytest.raises(ParameterError, match=r"calibration=.* sensor px per DMD px.*within a factor 1.25 of the "
                                             r"design's 0.1: the dots were not found"):
        calibrate(_synthetic_capture(truth, shape, sensor_shape), dmd_shape=shape, T=4, sensor_shape=sensor_shape,
                  frame_period_s=1.0, t0_s=0.0, nominal=truth, fill_factor=0.96, config_hash="abc",
                  distortion="none", max_edge_fraction=None)


def test_a_last_frame_without_dots_is_named():
    """No dot in the last frame's windows (a sweep of 100 DMD px per frame smears them out; here its
    capture is dark): the fit went on with a NaN shear ('geometry.offset=(nan, nan)')."""
    shape, sensor_shape = (64, 64), (100, 120)
    lit = _synthetic_capture(MISMATCH, shape, sensor_shape)

    def capture(pattern, t0, t1):
        image = lit(pattern, t0, t1)
        return image if t0 < 3 or np.all(pattern == 1) else 0 * image

    with pytest.raises(ParameterError, match=r"calibration='no dot found in both frame 0 and frame 3'.*smears a dot "
                                             r"over 1.31 px"):
        calibrate(capture, dmd_shape=shape, T=4, sensor_shape=sensor_shape, frame_period_s=1.0, t0_s=0.0,
                  nominal=MISMATCH, fill_factor=0.96, config_hash="abc", distortion="none")


def test_calibration_recovers_geometry_and_round_trips(tmp_path):
    shape, sensor_shape, T = (96, 96), (140, 160), 12
    nominal = Geometry(((1.3, 0), (0, 1.3)), (4.0, 3.5), (0, 1.3), (0.96, 0.96), diamond=True)
    cal = calibrate(
        _synthetic_capture(MISMATCH, shape, sensor_shape),
        dmd_shape=shape,
        T=T,
        sensor_shape=sensor_shape,
        frame_period_s=1.0,
        t0_s=0.0,
        nominal=nominal,
        fill_factor=0.96,
        config_hash="abc",
        distortion="none",
    )
    true_mag = np.sqrt(abs(np.linalg.det(np.asarray(MISMATCH.matrix))))
    assert cal.magnification_px == pytest.approx(true_mag, rel=5e-3)
    assert cal.geometry.shear_per_frame[1] == pytest.approx(1.31, rel=5e-3)
    assert cal.throughput == pytest.approx(250.0, rel=0.05)
    path = save_calibration(tmp_path / "cal.npz", cal)
    again = load_calibration(path, expected_hash="abc")
    assert again.geometry == cal.geometry and again.T == T
    with pytest.raises(ParameterError, match="calibration"):
        load_calibration(path, expected_hash="another")


def _calibrate_synthetic(truth: Geometry, shape, sensor_shape, *, T=8, samples=4, **options):
    nominal = Geometry(((1.3, 0), (0, 1.3)), truth.offset, (0, 1.3), (0.96, 0.96), diamond=True)
    return calibrate(_synthetic_capture(truth, shape, sensor_shape, samples), dmd_shape=shape, T=T,
                     sensor_shape=sensor_shape, frame_period_s=1.0, t0_s=0.0, nominal=nominal, fill_factor=0.96,
                     config_hash="abc", **options)


def test_calibration_finds_a_polynomial_distortion_and_the_blur_across_the_field():
    """A fifth-order distortion no radial term describes (1.4 px at the outer dots) and a blur
    from 0.6 to 1.8 px: ``auto`` chooses a polynomial by held-out dots and places the mirrors
    within 0.06 px RMS (the synthetic captures' own sampling leaves about that), where the
    radial model is 0.25 px off; the blur field follows the truth's."""
    shape, sensor_shape = (128, 128), (180, 200)
    coef = np.zeros((len(distortion_terms(5)), 2))
    coef[distortion_terms(5).index((5, 0)), 0] = 6.0  # row displacement ~ u^5
    coef[distortion_terms(5).index((1, 4)), 1] = -5.0  # column displacement ~ u v^4
    truth = dataclasses.replace(MISMATCH, centre=(90.0, 100.0), distortion_poly=tuple(map(tuple, coef)),
                                distortion_scale_px=110.0, psf_sigma_px=1.0,
                                psf_sigma_field_px=((0.6, 1.0, 1.4), (0.8, 1.2, 1.6), (1.0, 1.4, 1.8)))
    cal = _calibrate_synthetic(truth, shape, sensor_shape, samples=8, dot_spacing=12)
    assert distortion_model(cal.geometry) == "poly5"
    m, n = np.meshgrid(np.arange(8, 121, 8.0), np.arange(8, 121, 8.0), indexing="ij")
    moved = np.subtract(truth.dmd_to_sensor(m, n, 3.5), dataclasses.replace(truth, distortion_poly=()).dmd_to_sensor(
        m, n, 3.5))
    assert np.hypot(*moved).max() > 1.2
    radial = _calibrate_synthetic(truth, shape, sensor_shape, samples=8, dot_spacing=12, distortion="radial")
    errors = [np.sqrt(np.mean(np.sum(np.square(np.subtract(c.geometry.dmd_to_sensor(m, n, 3.5),
                                                            truth.dmd_to_sensor(m, n, 3.5))), axis=0)))
              for c in (cal, radial)]
    assert errors[0] < 0.06 and errors[1] > 3 * errors[0]
    fitted, true = (sigma_map(g, sensor_shape)[20:-20, 20:-20] for g in (cal.geometry, truth))
    assert np.abs(fitted - true).max() < 0.25
    assert np.corrcoef(fitted.ravel(), true.ravel())[0, 1] > 0.95
    # The operator blurs with the field only when asked (CameraConfig.field_psf).
    mask = np.ones(shape, np.float32)
    assert cal.operator(mask, field_psf=True).blur.weights is not None and cal.operator(mask).blur.weights is None


def test_the_sweep_carries_the_distorted_image_rigidly():
    """The distortion belongs to the DMD position: evaluated where the sweep had carried the image,
    it moved the 714 x 574 bench's last-frame dots by 0.95 px RMS from where they were rendered."""
    coef = np.zeros((len(distortion_terms(3)), 2))
    coef[0], coef[-1] = (2.0, -1.0), (0.5, 3.0)
    geometry = dataclasses.replace(MISMATCH, distortion_k1=1e-5, centre=(30.0, 40.0),
                                   distortion_poly=tuple(map(tuple, coef)), distortion_scale_px=50.0)
    m, n = np.meshgrid(np.arange(0, 60, 7.0), np.arange(0, 60, 9.0), indexing="ij")
    start = np.stack(geometry.dmd_to_sensor(m, n, 0.0))
    for frame in (0.5, 7.0, 30.25):
        moved = np.stack(geometry.dmd_to_sensor(m, n, frame)) - start
        expected = np.broadcast_to(np.multiply(geometry.shear_per_frame, frame)[:, None, None], moved.shape)
        np.testing.assert_allclose(moved, expected, atol=1e-9)
    assert np.abs(start - np.stack(dataclasses.replace(geometry, distortion_k1=0.0, distortion_poly=())
                                   .dmd_to_sensor(m, n, 0.0))).max() > 1.0


def test_no_distortion_is_chosen_where_there_is_none():
    model, scores = choose_distortion(*_dot_pairs(MISMATCH), diamond=True)
    assert model == "none" and set(scores) == set(DISTORTION_MODELS)


def _dot_pairs(geometry: Geometry):
    m, n = np.meshgrid(np.arange(4, 100, 8.0), np.arange(4, 100, 8.0), indexing="ij")
    dots = np.stack([m.ravel(), n.ravel()], axis=1)
    sensor = np.stack(geometry.dmd_to_sensor(dots[:, 0], dots[:, 1], 0.0), axis=1)
    return dots, sensor + np.random.default_rng(0).normal(0, 0.02, sensor.shape)


def test_dots_that_blur_into_each_other_are_refused():
    """Spots of sigma 4 px, 10 px apart, fill their windows: the dots must be further apart."""
    blurred = dataclasses.replace(MISMATCH, psf_sigma_px=4.0)
    with pytest.raises(DotsTooClose, match="dot pattern.*windows' edges"):
        _calibrate_synthetic(blurred, (96, 96), (140, 160), dot_spacing=8)
    assert _calibrate_synthetic(blurred, (96, 96), (140, 160), dot_spacing=24).geometry.psf_sigma_px == (
        pytest.approx(4.0, rel=0.1))


def test_a_forced_distortion_model_needs_the_dots_to_determine_it():
    def capture(pattern, t0, t1):
        raise AssertionError("nothing is captured for a model the dots cannot determine")

    nominal = Geometry(((1.3, 0), (0, 1.3)), (4.0, 3.5), (0, 1.3), (0.96, 0.96))
    with pytest.raises(ParameterError, match="poly5 has 21 unknowns per axis and needs at least 42 dots") as info:
        calibrate(capture, dmd_shape=(32, 32), T=4, sensor_shape=(50, 56), frame_period_s=1.0, t0_s=0.0,
                  nominal=nominal, fill_factor=0.96, config_hash="abc", distortion="poly5", dot_spacing=8)
    assert info.value.name == "distortion"


@pytest.mark.parametrize(("shape", "T", "flat_frames"), [((64, 64), 4, None), ((48, 48), 31, None), ((48, 48), 31, 1)])
def test_the_captures_light_per_mirror_is_compared_only_where_asked(shape, T, flat_frames):
    """A lab's recorded powers are checked (an open capture 2x too bright); a simulated
    calibration's are the render's own, and its blurred spots (bench.focus = paraxial) were refused.
    A flat swept over T = 31 frames is compared at frame 0's share of it: divided by T, the pixels
    that fewer frames reach near the sweep's start refused a right 48 x 48 lab (ratio 1.64)."""
    sensor_shape = (shape[0] * 4 // 3 + 12, shape[1] * 4 // 3 + round(1.31 * T) + 12)
    clean = _synthetic_capture(MISMATCH, shape, sensor_shape, samples=2)

    def capture(pattern, t0, t1, scale=1.0):
        image = clean(pattern, t0, t1)
        return scale * image if np.all(pattern == 1) else image

    options = dict(dmd_shape=shape, T=T, sensor_shape=sensor_shape, frame_period_s=1.0, t0_s=0.0, nominal=MISMATCH,
                   fill_factor=0.96, config_hash="abc", distortion="none", measure_psf=False, dot_spacing=12,
                   flat_frames=flat_frames)
    calibrate(functools.partial(capture, scale=2.0), **options)
    calibrate(capture, **options, max_light_ratio=1.15)
    with pytest.raises(ParameterError, match=r"dots with 0.5\d* times the light per mirror"):
        calibrate(functools.partial(capture, scale=2.0), **options, max_light_ratio=1.15)


def test_the_flat_fields_span_is_checked_before_any_capture():
    def capture(pattern, t0, t1):
        raise AssertionError("nothing is captured for a span the exposure does not hold")

    options = dict(dmd_shape=(32, 32), T=4, sensor_shape=(50, 56), frame_period_s=1.0, t0_s=0.0, nominal=MISMATCH,
                   fill_factor=0.96, config_hash="abc")
    for bad in (0, 5, 2.5):
        with pytest.raises(ParameterError, match="flat_frames") as info:
            calibrate(capture, **options, flat_frames=bad)
        assert info.value.name == "flat_frames"
    with pytest.raises(ParameterError, match="> 0 for a flat field swept over 4 frames") as info:
        calibrate(capture, **options, flat_smoothing_px=0.0)
    assert info.value.name == "flat_smoothing_px"


def test_measured_kernels_blur_as_convolutions_blended_across_the_field():
    """One kernel is a plain zero-padded convolution; a grid of them gives a corner region's own
    point image there, conserves light away from the edges, and its adjoint and the
    torch path (with its gradient) are exact."""
    from scipy.signal import convolve2d

    shape = (42, 57)  # the regions' centres on pixels: rows 10 and 31, columns 9, 28 and 47
    image = np.random.default_rng(0).random(shape).astype(np.float32)
    other = np.random.default_rng(1).random(shape).astype(np.float32)
    one = dataclasses.replace(KERNEL_BLUR, psf_kernels=((KERNEL_BLUR.psf_kernels[1][2],),))
    np.testing.assert_allclose(blur(one, image), convolve2d(image, np.asarray(one.psf_kernels[0][0]), mode="same"),
                               atol=1e-5)
    A = SensorGridOperator(np.ones((4, 4), np.float32), 1, KERNEL_BLUR, shape)
    kernels = np.asarray(KERNEL_BLUR.psf_kernels)
    w_rows, w_cols = field_weights(kernels.shape[:2], shape)
    blend = sum(np.outer(w_rows[a], w_cols[b]) * convolve2d(image, kernels[a, b], mode="same")
                for a in range(kernels.shape[0]) for b in range(kernels.shape[1]))
    np.testing.assert_allclose(A.blur(image), blend, atol=1e-5)
    # Beyond the outer centres a corner region's kernel is all there is.
    for (a, b), (i, j) in {(0, 0): (7, 6), (1, 2): (34, 50)}.items():
        delta = np.zeros(shape, np.float32)
        delta[i, j] = 1.0
        np.testing.assert_allclose(A.blur(delta)[i - 3 : i + 4, j - 3 : j + 4], kernels[a, b], atol=1e-6)
    assert np.vdot(A.blur(image), other) == pytest.approx(np.vdot(image, A.blur(other, True)), rel=1e-5)
    assert A.blur(np.ones(shape, np.float32))[5:-5, 5:-5] == pytest.approx(1.0, abs=1e-5)
    for transpose in (False, True):
        direct = A.blur.kernels(torch.tensor(image, dtype=torch.float64), transpose)
        np.testing.assert_allclose(direct.numpy(), A.blur(image, transpose), atol=1e-5)
    for blur_of in (A.blur, lambda t: A.blur.kernels(t, False)):  # through numpy (the CPU's) and torch's own
        x = torch.tensor(image, requires_grad=True)
        (blur_of(x) * torch.from_numpy(other)).sum().backward()
        np.testing.assert_allclose(x.grad.numpy(), A.blur(other, True), atol=1e-5)


def test_geometry_refuses_kernels_that_do_not_keep_the_light():
    half = np.asarray(KERNEL_BLUR.psf_kernels) * 0.5
    with pytest.raises(ParameterError, match=r"geometry.psf_kernels=.*summing to 0.5.*each sum to 1"):
        dataclasses.replace(KERNEL_BLUR, psf_kernels=tuple(map(tuple, half.tolist())))
    with pytest.raises(ParameterError, match="geometry.psf_kernels=.*odd side"):
        dataclasses.replace(KERNEL_BLUR, psf_kernels=((((0.5, 0.5), (0.0, 0.0)),),))


def test_fit_kernels_recovers_a_blur_that_is_no_gaussian():
    """Dots 8 px apart (their spots apart) blurred by off-centre rings, different in each half
    of the field: the fitted kernels are the rings, the right way round."""
    rng = np.random.default_rng(3)
    shape = (60, 80)
    sharp = np.zeros(shape)
    sharp[4:56:8, 4:76:8] = rng.uniform(0.5, 1.0, (7, 9))
    truth = tuple(zip(*ring_kernels((2, 1)), strict=True))  # the off-centre ring on the right
    # Between the halves' centres (columns 19.5 and 59.5) the truth is a blend of both.
    sharp[:, 17:63] = 0.0
    capture = blur(dataclasses.replace(MISMATCH, psf_kernels=truth), sharp)
    fitted = fit_kernels([sharp], [capture], np.ones(shape, bool), 2, 3)
    np.testing.assert_allclose(fitted[0, 0], truth[0][0], atol=2e-3)
    np.testing.assert_allclose(fitted[1, 1], truth[0][1], atol=2e-3)


def test_calibration_measures_a_blur_that_is_no_gaussian_and_keeps_it(tmp_path):
    """Dots blurred by a ring: the held-out capture chooses measured kernels over both
    Gaussians, the operator across the field uses it (the median one its Gaussian), placed
    where the dots are it predicts the truth's mask frame far better than the fitted
    Gaussian, and the file keeps it."""
    shape, sensor_shape = (64, 64), (96, 110)
    truth = dataclasses.replace(MISMATCH, psf_sigma_px=0.0, psf_kernels=ring_kernels((1, 1), radius=4))
    cal = _calibrate_synthetic(truth, shape, sensor_shape, distortion="none")
    errors = cal.psf_errors
    assert min(errors, key=errors.get).startswith("kernels") and cal.geometry.psf_kernels
    assert errors["kernels_1x1"] < 0.6 * min(errors["gaussian"], errors["gaussian_field"])
    mask = make_mask(MaskConfig("spca", 8), shape).mask
    assert cal.operator(mask).blur.kernels is None and cal.operator(mask, field_psf=True).blur.kernels is not None
    ones = np.ones((8, *shape), np.float32)
    frame = SensorGridOperator(mask, 8, truth, sensor_shape).forward(ones)
    # The blur alone: the dots' positions (the geometry's own error, 0.1 px here) left out.
    misfit = {name: frame_model_error(frame, SensorGridOperator(mask, 8, geometry, sensor_shape).forward(ones))
              for name, geometry in (("kernels", dataclasses.replace(truth, psf_kernels=cal.geometry.psf_kernels)),
                                     ("gaussian", dataclasses.replace(truth, psf_kernels=(),
                                                                      psf_sigma_px=cal.geometry.psf_sigma_px)))}
    assert misfit["kernels"] < 0.5 * misfit["gaussian"]
    again = load_calibration(save_calibration(tmp_path / "cal.npz", cal))
    assert again.geometry == cal.geometry and again.psf_errors == cal.psf_errors
    no_psf = _calibrate_synthetic(truth, shape, sensor_shape, distortion="none", measure_psf=False)
    assert not no_psf.geometry.psf_kernels and no_psf.psf_errors is None


def test_a_gaussian_blur_keeps_the_gaussian():
    """Where the dots' blur is a Gaussian, the kernels predict no better, and the simpler model stays."""
    cal = _calibrate_synthetic(dataclasses.replace(MISMATCH, psf_sigma_px=1.2), (64, 64), (96, 110),
                               distortion="none")
    assert not cal.geometry.psf_kernels and set(cal.psf_errors) >= {"gaussian", "kernels_1x1"}


def test_kernels_with_zeros_leave_no_rounding_where_no_light_arrives():
    """A kernel whose outer ring is 0 (a fitted kernel cut at 0): A A^T 1 is exactly 0 wherever
    the exact sum is, not the FFTs' 1e-8, which GAP divided by; a tiny sensor with more
    regions than pixels still blurs."""
    from scipy.signal import convolve2d

    core = np.zeros((7, 7))
    core[2:5, 2:5] = 1 / 9
    geometry = dataclasses.replace(MISMATCH, psf_kernels=((tuple(map(tuple, core)),),))
    mask = np.zeros((12, 12), np.float32)
    mask[5, 5] = 1.0
    A = SensorGridOperator(mask, 2, geometry, (24, 30))
    spread_back = convolve2d(np.ones((24, 30)), core[::-1, ::-1], mode="same").ravel()  # B^T 1
    exact = convolve2d((A.sampling @ (A.sampling.T @ spread_back)).reshape(24, 30), core, mode="same")
    sums = A.row_sums_AAt()
    assert (exact <= 1e-12).sum() > 100 and np.all(sums[exact <= 1e-12] == 0)
    np.testing.assert_allclose(sums, exact, atol=1e-6)
    tiny = dataclasses.replace(KERNEL_BLUR, psf_kernels=ring_kernels((5, 5), radius=1))
    assert blur(tiny, np.ones((2, 3))).shape == (2, 3)


def test_fit_kernels_ignores_dots_cut_by_an_edge_and_fills_a_region_without_dots():
    """Dots at the sensor's edge and beyond the lit area (their light partly uncounted) would
    bias the fit; a region without dots takes the whole field's kernel, not a delta."""
    shape = (40, 60)
    sharp = np.zeros(shape)
    sharp[1:40:8, 1:30:8] = 1.0  # dots down to the edges, all in the left half
    truth = ring_kernels((1, 1), radius=3)
    capture = blur(dataclasses.replace(MISMATCH, psf_kernels=truth), sharp)
    where = np.ones(shape, bool)
    where[:, 20:] = False  # the dots at column 17 spread past the lit area
    fitted = fit_kernels([sharp], [capture], where, 2, 3)
    for kernel in fitted.reshape(-1, 7, 7):
        np.testing.assert_allclose(kernel, truth[0][0], atol=1e-4)
