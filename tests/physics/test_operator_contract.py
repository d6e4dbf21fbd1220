"""The operator contract, checked on every operator of ``operator_cases.CASES``."""

import numpy as np
import pytest
import torch
from operator_cases import CASES

from physics import ForwardOperator, ParameterError, StreakOperator


@pytest.fixture(params=CASES, ids=[c.name for c in CASES])
def case(request):
    return request.param


def _pair(op, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random(op.video_shape).astype(np.float32), rng.standard_normal(op.measurement_shape).astype(np.float32))


def test_shapes_and_bad_shapes(case):
    op = case.build()
    assert isinstance(op, ForwardOperator)
    x, y = _pair(op)
    assert op.forward(x).shape == tuple(op.measurement_shape)
    assert op.adjoint(y).shape == tuple(op.video_shape)
    assert op.video_shape == (op.T, *op.mask.shape)
    with pytest.raises(ParameterError, match="^x="):
        op.forward(x[:-1])
    with pytest.raises(ParameterError, match="^y="):
        op.adjoint(y[:, :-1])


def test_adjoint_is_exact_in_numpy_and_torch(case):
    op = case.build()
    assert op.adjointness_error(backend="numpy") < 1e-5
    assert op.adjointness_error(backend="torch") < 1e-12


def test_numpy_and_torch_agree(case):
    op = case.build()
    x, y = _pair(op, seed=1)
    np.testing.assert_allclose(op.forward(torch.from_numpy(x)).numpy(), op.forward(x), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(op.adjoint(torch.from_numpy(y)).numpy(), op.adjoint(y), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_tensors_keep_their_dtype(case, dtype):
    op = case.build()
    x, y = _pair(op, seed=2)
    for apply, array in ((op.forward, x), (op.adjoint, y)):
        out = apply(torch.from_numpy(array).to(dtype))
        assert out.dtype == dtype
        reference = apply(array)
        np.testing.assert_allclose(out.float().numpy(), reference, rtol=0.05, atol=0.05 * np.abs(reference).max())


def test_torch_path_passes_gradcheck(case):
    op = case.build()
    x = torch.rand(op.video_shape, dtype=torch.float64, requires_grad=True)
    y = torch.rand(op.measurement_shape, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(op.forward, (x,), eps=1e-6, atol=1e-6)
    assert torch.autograd.gradcheck(op.adjoint, (y,), eps=1e-6, atol=1e-6)


def test_second_derivatives_flow_through_the_operator(case):
    """The sensor-grid operator's gradient A^T w came back without a graph: a gradient
    penalty or a Hessian-vector product through it added nothing, without a word."""
    op = case.build()
    x = torch.rand(op.video_shape, dtype=torch.float64, requires_grad=True)
    w = torch.rand(op.measurement_shape, dtype=torch.float64, requires_grad=True)
    (gx,) = torch.autograd.grad((op.forward(x) * w).sum(), x, create_graph=True)  # A^T w
    (gw,) = torch.autograd.grad(gx.sum(), w)  # d(1 . A^T w)/dw = A 1
    np.testing.assert_allclose(gw.numpy(), op.forward(np.ones(op.video_shape, np.float32)), rtol=1e-5, atol=1e-6)


def _smooth_video(shape):
    """A scene-like video (T, H, W) in [0.2, 0.9]: a gradient and a moving blob."""
    T, H, W = shape
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    frames = [0.2 + 0.3 * c / W + 0.4 * np.exp(-((r - H / 2) ** 2 + (c - W / 4 - k) ** 2) / (0.1 * H * W))
              for k in range(T)]
    return np.stack(frames).astype(np.float32)


def test_expand_after_forward_recovers_the_samples_of_an_spca(case):
    if not case.spca:
        pytest.skip("a multiplexed mask: expand gives the mean of the samples sharing a pixel")
    op = case.build()
    x = _smooth_video(op.video_shape)
    samples = op.expand(op.forward(x), **case.expand_options)
    assert samples.known.shape == x.shape and samples.known.any()
    np.testing.assert_array_equal(samples.known, op.known())
    error = samples.values[samples.known] - x[samples.known]
    assert np.sqrt(np.mean(error**2)) <= case.expand_rms
    assert not samples.values[~samples.known].any()


def test_expand_takes_the_options_that_the_methods_pass(case):
    """NNI, linear and cubic ask every operator's expand for its frame-to-frame prior
    (``temporal``); an override of ``expand`` that took ``y`` alone broke them."""
    op = case.build()
    samples = op.expand(op.forward(_smooth_video(op.video_shape)), temporal="auto", iterations=5)
    assert samples.values.shape == op.video_shape


def test_row_sums_majorise_AAt(case):
    op = case.build()
    d = np.asarray(op.row_sums_AAt(), np.float64)
    assert d.shape == tuple(op.measurement_shape) and d.min() >= 0
    np.testing.assert_allclose(op.row_sums_AAt(torch.zeros(1)).numpy(), d, rtol=1e-5, atol=1e-7)
    rng = np.random.default_rng(3)
    for _ in range(5):
        v = rng.standard_normal(op.measurement_shape).astype(np.float32)
        # v^T diag(A A^T 1) v >= v^T A A^T v = |A^T v|^2 for an operator with non-negative entries
        assert np.sum(d * v.astype(np.float64) ** 2) >= np.sum(np.asarray(op.adjoint(v), np.float64) ** 2) * (1 - 1e-5)


def test_support_is_what_reaches_the_sensor(case):
    op = case.build()
    support = op.support()
    assert support.size and np.all(op.known().ravel()[support])
    x = np.zeros(int(np.prod(op.video_shape)), np.float32)
    x[np.setdiff1d(np.arange(x.size), support)] = 1.0
    assert not np.asarray(op.forward(x.reshape(op.video_shape))).any()


def test_check_measurement_names_what_does_not_fit(case):
    op = case.build()
    rows, cols = op.measurement_shape
    assert op.check_measurement(np.zeros((rows, cols))).dtype == np.float32
    with pytest.raises(ParameterError, match=r"^y=.*\(\d+, \d+\) measurement"):  # the measurement does not fit
        op.check_measurement(np.zeros((rows + 1, cols)))
    with pytest.raises(ParameterError, match=r"^y=.* cropped, or T is too large"):
        op.check_measurement(np.zeros((rows, cols - 1)))
    with pytest.raises(ParameterError, match="NaN"):
        op.check_measurement(np.full((rows, cols), np.nan))


def test_operator_module_batches_and_differentiates(case):
    from physics.torch_module import OperatorModule

    operator = case.build()
    module = OperatorModule(operator)
    rng = np.random.default_rng(3)
    x = torch.tensor(rng.random((2, 3, *operator.video_shape)), dtype=torch.float32, requires_grad=True)
    y = module(x)
    assert y.shape == (2, 3, *operator.measurement_shape)
    np.testing.assert_allclose(y[1, 2].detach().numpy(), operator.forward(x[1, 2].detach().numpy()),
                               rtol=1e-5, atol=1e-6)
    w = torch.tensor(rng.random(tuple(y.shape)), dtype=torch.float32)
    (y * w).sum().backward()
    np.testing.assert_allclose(x.grad.numpy(), module.adjoint(w).numpy(), rtol=1e-4, atol=1e-5)
    with pytest.raises(ParameterError, match="x"):
        module(x[0])
    with pytest.raises(ParameterError, match=r"x=.*a ndarray.*torch.from_numpy"):
        module(x.detach().numpy())
    with pytest.raises(ParameterError, match=r"x=\(0, 3, .*B and C at least 1"):
        module(x[:0])


def test_integer_and_bool_tensors_are_taken_as_float_as_numpy_takes_them():
    """A grey mask times an integer tensor was truncated to 0 (and a bool tensor gave a bool measurement)."""
    operator = StreakOperator(np.full((4, 4), 0.5, np.float32), 2)
    expected = operator.forward(np.ones((2, 4, 4), np.int64))
    for dtype in (torch.int64, torch.bool):
        got = operator.forward(torch.ones(2, 4, 4, dtype=dtype))
        assert got.is_floating_point()
        np.testing.assert_allclose(got.numpy(), expected)
