import numpy as np
import pytest
import torch
from operator_cases import MISMATCH

from optics_sim.bench.calibration import calibrate, load_calibration, save_calibration
from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from physics._validate import ParameterError
from physics.sensor_grid import Geometry, SensorGridOperator, open_response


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


def test_factored_blur_equals_the_explicit_matrix():
    """The blur and gain stay factors of the operator; they must equal the multiplied-out matrix."""
    import scipy.sparse as sp

    T = 3
    mask = make_mask(MaskConfig("spca", T), (10, 12)).mask
    shape = (20, 26)
    gain = np.random.default_rng(4).uniform(0.8, 1.2, shape).astype(np.float32)
    A = SensorGridOperator(mask, T, MISMATCH, shape, gain=gain)
    b_rows, b_cols = A.blur
    explicit = sp.diags(gain.ravel()) @ sp.kron(b_rows, b_cols) @ A.sampling
    x = np.random.default_rng(5).random(A.video_shape).astype(np.float32)
    np.testing.assert_allclose(A.forward(x).ravel(), explicit @ x.ravel(), rtol=1e-5, atol=1e-6)
    # Each row of the 1-D blur sums to 1 away from the edges (light is only lost off the sensor).
    np.testing.assert_allclose(b_rows[5:-5].sum(1), 1.0, rtol=1e-5)


def test_expand_inverts_pixel_mismatch_and_blur():
    T = 8
    mask = make_mask(MaskConfig("spca", T), (32, 32)).mask
    A = SensorGridOperator(mask, T, MISMATCH, (50, 62))
    x = np.random.default_rng(3).random(A.video_shape).astype(np.float32)
    samples = A.expand(A.forward(x), iterations=200, damp=1e-5)
    err = samples.values[samples.known] - x[samples.known]
    assert np.sqrt(np.mean(err**2)) < 1e-3


def test_open_response_is_the_forward_of_an_open_dmd():
    for geometry in (MISMATCH, Geometry(((1.2, 0.0), (0.0, 1.25)), (3.0, 2.0), (0.0, 1.2), distortion_k1=2e-5,
                                        centre=(20.0, 25.0))):
        A = SensorGridOperator(np.ones((24, 30), np.float32), 1, geometry, (40, 50), time_samples=3)
        np.testing.assert_allclose(open_response(geometry, (24, 30), (40, 50), time_samples=3),
                                   A.forward(np.ones(A.video_shape, np.float32)), rtol=1e-5, atol=1e-6)


def test_smoothed_flat_field_removes_capture_noise():
    """A vignetting with 5 % per-pixel capture noise: the smoothed gain is within 1 %, the raw one is not."""
    shape, sensor_shape, T = (64, 64), (100, 120), 4
    clean = _synthetic_capture(MISMATCH, shape, sensor_shape)
    rows, cols = np.mgrid[: sensor_shape[0], : sensor_shape[1]]
    vignetting = 1.0 - 0.2 * (((rows - 50) / 60.0) ** 2 + ((cols - 60) / 70.0) ** 2)
    rng = np.random.default_rng(4)

    def capture(pattern, t0, t1):
        image = clean(pattern, t0, t1) * vignetting
        return image * (1 + 0.05 * rng.standard_normal(image.shape)) if np.all(pattern == 1) else image

    errors = {}
    for sigma in (0.0, 4.0):
        cal = calibrate(capture, dmd_shape=shape, T=T, sensor_shape=sensor_shape, frame_period_s=1.0, t0_s=0.0,
                        nominal=MISMATCH, fill_factor=0.96, config_hash="abc", distortion=False,
                        flat_smoothing_px=sigma)
        model = open_response(cal.geometry, shape, sensor_shape)
        inner = model > 0.9 * model.max()
        truth = vignetting[inner] / np.median(vignetting[model > 0.5 * model.max()])
        errors[sigma] = np.sqrt(np.mean((cal.gain[inner] / truth - 1) ** 2))
    assert errors[4.0] < 0.01 < errors[0.0]


def _synthetic_capture(truth: Geometry, shape, sensor_shape):
    def capture(pattern, t0, t1):
        frame = int(round(t0))
        moved = Geometry(
            truth.matrix,
            tuple(np.add(truth.offset, np.multiply(truth.shear_per_frame, frame))),
            truth.shear_per_frame,
            truth.footprint,
            truth.diamond,
            psf_sigma_px=truth.psf_sigma_px,
        )
        return 250.0 * SensorGridOperator(pattern, 1, moved, sensor_shape).forward(np.ones((1, *shape), np.float32))

    return capture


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
        distortion=False,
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
