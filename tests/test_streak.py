import numpy as np
import pytest
import torch

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from physics._validate import ParameterError
from physics.noise import NoiseConfig, add_noise


@pytest.mark.parametrize(("kind", "T", "shear"), [("spca", 8, 1), ("random", 5, 1), ("bernoulli", 6, 2)])
def test_adjoint_dot_product(kind, T, shear):
    rng = np.random.default_rng(0)
    mask = make_mask(MaskConfig(kind, T, seed=1), (20, 23)).mask * rng.uniform(0.5, 1.0, (20, 23))
    A = StreakOperator(mask, T, shear)
    x = rng.standard_normal(A.video_shape)
    y = rng.standard_normal(A.measurement_shape)
    assert np.vdot(A.forward(x), y) == pytest.approx(np.vdot(x, A.adjoint(y)), rel=1e-10)


def test_forward_matches_equation_one_by_hand():
    mask = np.array([[1, 0, 1]], np.float32)
    x = np.arange(2 * 1 * 3, dtype=np.float32).reshape(2, 1, 3) + 1  # frames [1 2 3], [4 5 6]
    y = StreakOperator(mask, 2).forward(x)
    np.testing.assert_array_equal(y, [[1, 4, 3, 6]])


def test_torch_matches_numpy_and_is_differentiable():
    A = StreakOperator(make_mask(MaskConfig("random", 6), (12, 15)).mask, 6)
    x = np.random.default_rng(1).random(A.video_shape).astype(np.float32)
    xt = torch.tensor(x, requires_grad=True)
    yt = A.forward(xt)
    np.testing.assert_allclose(yt.detach().numpy(), A.forward(x), rtol=1e-6)
    w = torch.randn(A.measurement_shape)
    (yt * w).sum().backward()
    np.testing.assert_allclose(xt.grad.numpy(), A.adjoint(w.numpy()), rtol=1e-5, atol=1e-6)


def test_expand_recovers_samples_for_spca_and_means_for_multiplexed():
    T = 8
    A = StreakOperator(make_mask(MaskConfig("spca", T), (16, 24)).mask, T)
    x = np.random.default_rng(2).random(A.video_shape).astype(np.float32)
    s = A.expand(A.forward(x))
    np.testing.assert_allclose(s.values[s.known], x[s.known], rtol=1e-6)
    assert s.static_pattern
    # A constant scene stays constant through a multiplexed expansion (it averages).
    B = StreakOperator(make_mask(MaskConfig("bernoulli", T, seed=3), (16, 24)).mask, T)
    s = B.expand(B.forward(np.full(B.video_shape, 0.4, np.float32)))
    np.testing.assert_allclose(s.values[s.known], 0.4, rtol=1e-6)
    # A grey multiplexed mask too: its samples took C_k y / sum C^2 (0.28 to 1.30 of a uniform 1).
    rng = np.random.default_rng(5)
    grey = (rng.random((8, 8)) > 0.4) * (0.2 + 0.8 * rng.random((8, 8)))
    G = StreakOperator(grey, 4)
    s = G.expand(G.forward(np.ones(G.video_shape, np.float32)))
    np.testing.assert_allclose(s.values[s.known], 1.0, rtol=1e-6)


def test_shape_errors_name_parameter():
    A = StreakOperator(np.ones((4, 5)), 3)
    with pytest.raises(ParameterError, match="x"):
        A.forward(np.zeros((2, 4, 5)))
    with pytest.raises(ParameterError, match="mask"):
        StreakOperator(np.full((4, 5), np.nan), 3)


def test_noise_statistics():
    rng = np.random.default_rng(0)
    y = np.full((200, 200), 0.5, np.float32)
    g = add_noise(y, NoiseConfig(sigma=0.05), rng)
    assert g.std() == pytest.approx(0.05, rel=0.05)
    p = add_noise(y, NoiseConfig(photons=100.0), rng)
    assert p.var() == pytest.approx(0.5 / 100.0, rel=0.1)
    with pytest.raises(ParameterError, match="noise.sigma"):
        NoiseConfig(sigma=-1)
