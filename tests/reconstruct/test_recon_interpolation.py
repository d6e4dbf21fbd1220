import numpy as np
import pytest
from recon_cases import setup

from reconstruct import METHODS, reconstruct


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_interpolation_is_exact_on_a_plane(method):
    """Both interpolants reproduce an affine image inside the hull and match the samples everywhere."""
    _, operator, _ = setup("spca", T=4, size=32)
    r, c = np.mgrid[0:32, 0:32]
    plane = (0.1 + 0.01 * r + 0.02 * c).astype(np.float32)
    video = np.stack([plane * (1 + 0.1 * k) for k in range(4)])
    out = reconstruct(operator.forward(video), operator, method).video
    known = operator.expand(operator.forward(video)).known
    assert np.allclose(out[known], video[known], atol=1e-5)
    inner = (slice(None), slice(4, -4), slice(4, -4))
    assert np.allclose(out[inner], video[inner], atol=1e-4)
    assert np.all(np.isfinite(out))


def test_cubic_beats_nearest_on_a_smooth_scene():
    video, operator, y = setup("spca", T=4, size=32)
    err = {m: np.abs(reconstruct(y, operator, m).video - video).mean() for m in ("nni", "linear", "cubic")}
    assert err["cubic"] < err["nni"] and err["linear"] < err["nni"]


def test_all_methods_registered():
    assert {"nni", "linear", "cubic", "gaptv", "inr-paper", "inr", "inr-physics"} <= set(METHODS)
