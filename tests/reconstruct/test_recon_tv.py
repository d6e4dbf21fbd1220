import numpy as np
import pytest
from skimage.restoration import denoise_tv_chambolle

from reconstruct.tv import denoise_tv, tv_norm


@pytest.mark.parametrize("space_time", [False, True])
def test_matches_scikit_image(space_time):
    video = np.random.default_rng(1).random((5, 20, 24)).astype(np.float32)
    ours = denoise_tv(video, 0.1, n_iter=7, space_time=space_time)
    reference = denoise_tv_chambolle(video, weight=0.1, max_num_iter=7, eps=0.0, channel_axis=None if space_time else 0)
    assert np.allclose(ours, reference, atol=1e-5)


def test_temporal_weight_changes_only_the_time_coupling():
    video = np.random.default_rng(2).random((4, 12, 12)).astype(np.float32)
    weak = denoise_tv(video, 0.2, n_iter=10, space_time=True, temporal_weight=1e-6)
    per_frame = denoise_tv(video, 0.2, n_iter=10, space_time=False)
    strong = denoise_tv(video, 0.2, n_iter=10, space_time=True, temporal_weight=2.0)
    assert not np.allclose(strong, per_frame, atol=1e-3)
    # tau differs (1/6 vs 1/4), so only approximately equal after a few iterations
    assert np.abs(weak - per_frame).mean() < 0.02


def test_denoising_lowers_tv():
    video = np.random.default_rng(3).random((3, 16, 16)).astype(np.float32)
    assert tv_norm(denoise_tv(video, 0.1)) < 0.5 * tv_norm(video)


@pytest.mark.parametrize("space_time", [False, True])
def test_the_tv_it_returns_is_that_of_its_result(space_time):
    """``return_tv`` gives tv_norm of the denoised video (GAP-TV's objective reads it), from a
    warm dual too, and the result is the one without it."""
    import torch

    video = torch.from_numpy(np.random.default_rng(4).random((4, 14, 18)).astype(np.float32))
    dual = torch.zeros((3 if space_time else 2, *video.shape))
    out, tv = denoise_tv(video, 0.1, n_iter=3, space_time=space_time, temporal_weight=0.5, dual=dual.clone(),
                         return_tv=True)
    assert tv == tv_norm(out, space_time=space_time, temporal_weight=0.5)
    plain = denoise_tv(video, 0.1, n_iter=3, space_time=space_time, temporal_weight=0.5, dual=dual.clone())
    assert torch.equal(out, plain) and tv < tv_norm(video, space_time=space_time, temporal_weight=0.5)
