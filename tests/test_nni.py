import numpy as np
import pytest
import scipy.io

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from reconstruct import reconstruct, video_metrics


def test_nni_exact_on_static_piecewise_constant_scene():
    T = 7  # odd, so every pixel has one nearest block centre (no distance ties)
    # Blocks of T x T pixels, aligned with the SPCA kernel: each holds exactly one sample.
    blocks = np.random.default_rng(0).random((4, 5)).astype(np.float32)
    frame = np.kron(blocks, np.ones((T, T), np.float32))
    video = np.repeat(frame[None], T, axis=0)
    # One sample at each block centre (non-multiplexed: one open pixel per T columns).
    mask = np.zeros(frame.shape, np.float32)
    mask[T // 2 :: T, T // 2 :: T] = 1
    A = StreakOperator(mask, T)
    rec = reconstruct(A.forward(video), A, "nni").video
    np.testing.assert_allclose(rec, video, atol=1e-6)


def test_nni_spca_beats_random_on_drop(cacti_dir):
    video = scipy.io.loadmat(cacti_dir / "drop40.mat")["orig"][:, :, :16].transpose(2, 0, 1) / 255.0
    scores = {}
    for kind in ("spca", "random"):
        A = StreakOperator(make_mask(MaskConfig(kind, 16), video.shape[1:]).mask, 16)
        scores[kind] = video_metrics(video, reconstruct(A.forward(video), A, "nni").video)["psnr_db"]
    assert scores["spca"] > scores["random"] > 15


def test_reconstruct_rejects_nan_and_unknown_method():
    A = StreakOperator(np.ones((4, 4)), 2)
    y = np.zeros(A.measurement_shape)
    with pytest.raises(ValueError, match="method="):
        reconstruct(y, A, "no-such-method")
    y[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        reconstruct(y, A, "nni")
