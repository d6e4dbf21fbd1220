"""The operator contract: what every COSUP forward model offers the reconstruction methods.

A forward model is a linear map ``A`` from a video ``x`` of shape ``(T, H, W)`` on the
DMD grid (frame, row, column) to a measurement ``y`` of shape ``(rows, cols)``; the
coded aperture ``mask`` (H, W) is part of it. :class:`ForwardOperator` checks shapes
at the boundary and leaves the arithmetic to its subclasses, which implement it once
for numpy arrays and torch tensors alike (the torch path differentiable), or for numpy
only, which the base class then gives torch tensors through (:func:`through_numpy`). Solvers see
only this interface: ``forward``, ``adjoint``, ``expand`` (eq. 6), ``row_sums_AAt``
(the majorising diagonal of GAP), ``support`` and ``check_measurement``.
"""

from __future__ import annotations

import functools
import sys

import numpy as np

from ._validate import ParameterError, check_array, check_int, check_positive
from .samples import Samples

#: The scene's expected standard deviation about its mean, in scene units (the expansion's damping).
SCENE_CONTRAST = 0.25

#: The expected standard deviation of a voxel's change from one frame to the next, in
#: scene units (the expansion's ``temporal`` weight): half :data:`SCENE_CONTRAST`. Of
#: 0.25, 0.125 and 0.0625 (the weight 1, 2 and 4 times the damping), 0.125 and 0.0625
#: gave NNI the best mean on eight unseen bench scenes at T = 16 (docs/benchmarks.md).
FRAME_CHANGE = 0.125


def check_expand_options(damp, temporal, iterations):
    """:meth:`ForwardOperator.expand`'s ``damp``, ``temporal`` (numbers >= 0 or ``'auto'``) and
    ``iterations`` (an integer >= 1), checked by name."""
    checked = [value if value == "auto" else check_positive(name, value, allow_zero=True)
               for name, value in (("damp", damp), ("temporal", temporal))]
    return (*checked, check_int("iterations", iterations, low=1))


def frame_changes(known: np.ndarray):
    """The change of each voxel from one frame to the next, on the voxels ``known`` (T, H, W) bool.

    A sparse (changes, known voxels) matrix of +1 and -1: a row for every pixel known in
    frames t and t + 1, its columns those voxels' places among ``known``'s true entries
    (C order).
    """
    from scipy import sparse

    known = np.asarray(known, bool)
    place = np.full(known.shape, -1, np.int32)
    place[known] = np.arange(int(known.sum()), dtype=np.int32)
    both = known[1:] & known[:-1]
    later, earlier = place[1:][both], place[:-1][both]
    n = later.size
    rows = np.concatenate([np.arange(n), np.arange(n)])
    return sparse.csr_matrix((np.concatenate([np.ones(n), -np.ones(n)]), (rows, np.concatenate([later, earlier]))),
                             shape=(n, int(known.sum())))


def is_numpy(array) -> bool:
    """True for a numpy array, False for a torch tensor."""
    return isinstance(array, np.ndarray)


def like(array: np.ndarray, reference):
    """``array`` (numpy) in the backend of ``reference``: itself, or a torch tensor on its device and dtype."""
    if is_numpy(reference):
        return array
    import torch

    return torch.as_tensor(array, dtype=reference.dtype, device=reference.device)


def through_numpy(x, apply, apply_t):
    """``apply(x)`` of a torch tensor computed by a numpy function, differentiable in ``x`` to any order.

    Parameters
    ----------
    x : torch.Tensor
        Any device and dtype; it goes to the CPU for ``apply`` and the result comes back.
    apply, apply_t : callable
        A linear map on numpy arrays and its adjoint (the gradient: ``apply_t(grad)``).
    """
    return _numpy_function()(x, apply, apply_t)


@functools.cache
def _numpy_function():
    import torch

    def to_torch(array, reference):
        return torch.from_numpy(np.ascontiguousarray(array)).to(reference.device, reference.dtype)

    def to_numpy(tensor):
        tensor = tensor.detach().cpu()
        return (tensor.float() if tensor.dtype.itemsize < 4 else tensor).numpy()  # numpy lacks bfloat16

    class NumpyFunction(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x, apply, apply_t):
            ctx.linear, ctx.linear_t = apply, apply_t  # not ctx.apply: the engine's own method
            return to_torch(apply(to_numpy(x)), x)

        @staticmethod
        def backward(ctx, grad):
            # Through itself, so that second derivatives are right (see _fixed_sparse_matmul).
            return NumpyFunction.apply(grad, ctx.linear_t, ctx.linear), None, None

    return NumpyFunction.apply


class ForwardOperator:
    """Base class of the linear COSUP forward models.

    Subclasses set ``mask`` ((H, W) float32, transmissions in [0, 1]), ``T``, ``video_shape``
    ``(T, H, W)`` and ``measurement_shape`` ``(rows, cols)`` in their constructor and
    implement :meth:`_forward`, :meth:`_adjoint` (numpy and torch, or numpy only with
    :attr:`backends` ``("numpy",)``) and, where they have a faster one, :meth:`expand`
    (taking its keyword options, which the methods pass: ``damp``, ``temporal``,
    ``iterations``).
    """

    mask: np.ndarray
    T: int
    video_shape: tuple[int, int, int]
    measurement_shape: tuple[int, int]
    model_error: float = 0.0
    """The model's own relative error (root mean square, a fraction of the signal), beyond
    the measurement's noise: 0 for an exact model; a calibrated model measures it
    (``optics_sim.bench.shot``). :meth:`expand`'s automatic damping counts it as noise."""
    backends: tuple[str, ...] = ("numpy", "torch")
    """The array types :meth:`_forward` and :meth:`_adjoint` take. ``("numpy",)``: torch
    tensors (the INRs', GAP-TV's) reach them as numpy arrays on the CPU and come back
    differentiable, the gradient being the adjoint's (:func:`through_numpy`)."""

    def _forward(self, x):
        raise NotImplementedError(f"{type(self).__name__} must implement _forward(x): A x for a (T, H, W) numpy "
                                  "array or torch tensor (physics.ForwardOperator)")

    def _adjoint(self, y):
        raise NotImplementedError(f"{type(self).__name__} must implement _adjoint(y): A^T y for a (rows, cols) numpy "
                                  "array or torch tensor (physics.ForwardOperator)")

    def expand(self, y, *, damp: float | str = "auto", temporal: float | str = 0.0,
               iterations: int = 60) -> Samples:
        """Eq. 6 for any operator: the samples at the open voxels, by damped least squares.

        The open voxels are found about their mean value ``x0``,
        ``min |y - A x|^2 + damp^2 |x - x0|^2 + temporal^2 |D x|^2`` over the open voxels
        only (LSQR), ``D`` the change of each open voxel from one frame to the next. With a
        non-multiplexed mask the sensor holds more pixels than open voxels, so this
        inverts the pixel mismatch, the sub-pixel shear and the blur rather than
        averaging them; the damping keeps the deconvolution from amplifying noise. A
        mirror's voxels of consecutive frames land a sweep step (1.3 px) apart, closer
        than the relay's blur, so the differences between them are what the measurement
        determines least; ``temporal`` damps those as the scene's frame-to-frame changes
        are expected to be. The methods that interpolate each frame alone ask for it
        (NNI, linear, cubic: on eight unseen bench scenes NNI gained 0.5 dB with the
        median Gaussian blur and 2.1 dB with the measured kernels, whose sharper core
        resolves those differences more and so amplified their noise more); those with a
        model of time of their own (GAP-TV's space-time TV, the motion-compensated
        interpolation, the INRs) do not: on scenes that move fast it smooths what they
        would follow (docs/reconstruction.md). The ideal :class:`~physics.StreakOperator`
        replaces it all by its exact closed form.

        Parameters
        ----------
        y : (rows, cols) array
            Measurement in scene units.
        damp : float or 'auto'
            Tikhonov weight. ``'auto'``: the Wiener choice ``sigma_misfit / sigma_scene``,
            with the misfit the noise estimated from the finest scale of the measurement,
            as it is and divided by the model's image of a white scene (the smaller), on
            the pixels that image lights (not a dark border), and the model's own error
            (:attr:`model_error`) together (:func:`physics.noise.misfit_level`), and
            ``sigma_scene`` :data:`SCENE_CONTRAST`. The division takes out most of the coded texture that
            a sharp model puts on the sensor, which the plain estimate reads as noise (an
            unblurred multiplexed model's expansion was damped 2.5 dB below the best; now
            within 0.05 dB).
        temporal : float or 'auto'
            Weight of the frame-to-frame changes, >= 0 (0, the default: none). ``'auto'``: the Wiener
            choice ``sigma_misfit / sigma_change`` with ``sigma_change``
            :data:`FRAME_CHANGE`, that is ``damp`` times ``SCENE_CONTRAST / FRAME_CHANGE``.
        iterations : int
            LSQR iteration limit.
        """
        from scipy.sparse.linalg import LinearOperator, lsqr

        y = self.check_measurement(y)
        damp, temporal, iterations = check_expand_options(damp, temporal, iterations)
        if damp == "auto":
            damp = self.misfit_level(y) / SCENE_CONTRAST
        if temporal == "auto":
            temporal = damp * SCENE_CONTRAST / FRAME_CHANGE
        known = self.known()
        cols = np.flatnonzero(known.ravel())
        matvec, rmatvec = self._restricted(cols)
        rows = int(np.prod(self.measurement_shape))
        reach = rmatvec(np.ones(rows))
        x0 = float(y.sum() / max(reach.sum(), 1e-12))
        rhs = y.ravel().astype(np.float64) - x0 * matvec(np.ones(cols.size))
        if temporal > 0:
            changes = temporal * frame_changes(known)
            fit, fit_t = matvec, rmatvec

            def matvec(v):
                return np.concatenate([fit(v), changes @ v])

            def rmatvec(u):
                return fit_t(u[:rows]) + changes.T @ u[rows:]

            rhs = np.concatenate([rhs, np.zeros(changes.shape[0])])
        A = LinearOperator((rhs.size, cols.size), matvec=matvec, rmatvec=rmatvec, dtype=np.float64)
        solution = lsqr(A, rhs, damp=damp, iter_lim=iterations, atol=1e-8, btol=1e-8)[0] + x0
        values = np.zeros(int(np.prod(self.video_shape)), np.float32)
        values[cols] = solution
        return Samples(values=values.reshape(self.video_shape), known=known)

    def misfit_level(self, y) -> float:
        """The expected misfit of measurement ``y`` to this model (:func:`physics.noise.misfit_level`):
        its noise estimated on the pixels a white scene lights, and :attr:`model_error`."""
        from .noise import misfit_level

        white = np.asarray(self.forward(np.ones(self.video_shape, np.float32)))
        return misfit_level(y, self.model_error, response=white)

    def _restricted(self, cols: np.ndarray):
        """``(matvec, rmatvec)``: ``A`` on values of the voxels ``cols`` (flat, C order) and ``A^T`` back to them."""
        size = int(np.prod(self.video_shape))

        def matvec(v):
            x = np.zeros(size, np.float32)
            x[cols] = np.ravel(v)
            return np.asarray(self.forward(x.reshape(self.video_shape))).ravel()

        def rmatvec(u):
            y = np.reshape(u, self.measurement_shape).astype(np.float32)
            return np.asarray(self.adjoint(y)).ravel()[cols]

        return matvec, rmatvec

    def _check_shape(self, name: str, array, shape) -> None:
        """A real numpy array or torch tensor of ``shape`` (values are not scanned: the solvers' hot path)."""
        torch = sys.modules.get("torch")
        if not is_numpy(array) and not (torch is not None and isinstance(array, torch.Tensor)):
            raise ParameterError(name, array, "a numpy array or torch tensor")
        if (array.dtype.kind not in "biuf") if is_numpy(array) else array.is_complex():
            raise ParameterError(name, f"dtype {array.dtype}", "real numbers (a linear model of intensities)")
        if tuple(array.shape) != tuple(shape):
            raise ParameterError(name, tuple(array.shape), f"expected shape {tuple(shape)} for this operator")

    def forward(self, x):
        """Measurement ``A x`` (rows, cols) of a video ``x`` (T, H, W); numpy array or torch tensor."""
        self._check_shape("x", x, self.video_shape)
        return self._apply(self._forward, self._adjoint, x)

    def adjoint(self, y):
        """``A^T y`` (T, H, W) of a measurement ``y`` (rows, cols); numpy array or torch tensor."""
        self._check_shape("y", y, self.measurement_shape)
        return self._apply(self._adjoint, self._forward, y)

    def _apply(self, apply, apply_t, array):
        if not is_numpy(array) and not array.is_floating_point():
            array = array.float()  # as numpy promotes: an integer tensor truncated the grey mask's products
        if is_numpy(array) or "torch" in self.backends:
            out = apply(array)
        else:
            out = through_numpy(array, apply, apply_t)
        if is_numpy(out) != is_numpy(array):
            raise TypeError(f"{type(self).__name__}.{apply.__name__} returned a {type(out).__name__} for a "
                            f"{type(array).__name__}: return the input's array type, or declare "
                            "backends = ('numpy',) and the base class passes torch tensors through numpy")
        return out

    def known(self) -> np.ndarray:
        """Where :meth:`expand` puts samples, (T, H, W) bool: open voxels of the mask that reach the measurement."""
        reach = np.asarray(self.adjoint(np.ones(self.measurement_shape, np.float32))) > 0
        return np.broadcast_to(self.mask > 0, self.video_shape) & reach

    def subset(self, keep) -> ForwardOperator:
        """This operator seen through the measurement pixels where ``keep`` (rows, cols) is true.

        ``diag(keep) A``: the other pixels are held out (a validation split,
        :mod:`reconstruct.holdout`) or dead. Subclasses return an exact, fast version of
        themselves; the default wraps any operator (:class:`PixelSubset`).
        """
        return PixelSubset(self, keep)

    def row_sums_AAt(self, reference=None):
        """``A A^T 1``, the row sums of ``A A^T`` on the measurement grid, (rows, cols).

        For an operator with non-negative entries ``diag(A A^T 1)`` majorises ``A A^T``,
        so a projection with its inverse never overshoots (GAP's step); for eq. 1, whose
        ``A A^T`` is diagonal, it is that diagonal. With a torch tensor as ``reference``
        it is computed on its device and dtype.
        """
        ones = np.ones(self.measurement_shape, np.float32)
        if reference is not None:
            ones = like(ones, reference)
        return self.forward(self.adjoint(ones))

    def support(self) -> np.ndarray:
        """Flat indices (C order) of the voxels that reach the measurement (``A^T 1 > 0``)."""
        return np.flatnonzero(self.known().ravel())

    def check_measurement(self, y) -> np.ndarray:
        """Return ``y`` as float32 after checking it is finite and fits this operator.

        Raises
        ------
        ParameterError
            ``y`` with NaN/Inf or the wrong number of dimensions, or rows or a width that do
            not match the operator's mask and T.
        """
        y = check_array("y", y, ndim=2).astype(np.float32)
        want = tuple(self.measurement_shape)
        T, H, W = self.video_shape
        if y.shape == want:
            return y
        if y.shape[0] != want[0]:
            raise ParameterError(
                "y", f"shape {y.shape}", f"{want[0]} rows, the sensor rows of the operator's {H}x{W} mask "
                f"(a {want} measurement)"
            )
        if y.shape[1] < want[1]:
            raise ParameterError(
                "y",
                f"shape {y.shape}",
                f"{want[1]} columns, the width that T={T} frames of the operator's {H}x{W} mask sweep over: "
                "this one is cropped, or T is too large",
            )
        raise ParameterError("y", f"shape {y.shape}", f"the {want} measurement of the operator's {H}x{W} mask "
                             f"with T={T}")

    def adjointness_error(self, *, seed: int = 0, backend: str = "numpy") -> float:
        """``|<A x, y> - <x, A^T y>| / (|A x| |y|)`` for random ``x``, ``y`` (0 for an exact adjoint).

        Parameters
        ----------
        seed : int
            Seed of the random pair.
        backend : {'numpy', 'torch'}
            Which implementation to check (torch in float64).
        """
        rng = np.random.default_rng(seed)
        x = rng.standard_normal(self.video_shape)
        y = rng.standard_normal(self.measurement_shape)
        if backend == "torch":
            import torch

            x, y = torch.from_numpy(x), torch.from_numpy(y)
            ax, aty = self.forward(x).numpy(), self.adjoint(y).numpy()
            x, y = x.numpy(), y.numpy()
        elif backend == "numpy":
            x, y = x.astype(np.float32), y.astype(np.float32)
            ax, aty = self.forward(x), self.adjoint(y)
        else:
            raise ParameterError("backend", backend, "must be 'numpy' or 'torch'")
        lhs = np.vdot(np.asarray(ax, np.float64), y)
        rhs = np.vdot(x.astype(np.float64), np.asarray(aty, np.float64))
        return float(abs(lhs - rhs) / max(np.linalg.norm(ax) * np.linalg.norm(y), 1e-300))


def check_keep(keep, shape) -> np.ndarray:
    """``keep`` as a (rows, cols) float32 0/1 array of the measurement ``shape``, else a ParameterError."""
    keep = check_array("keep", keep, ndim=2)
    if keep.shape != tuple(shape):
        raise ParameterError("keep", keep, f"a mask of the measurement's shape {tuple(shape)}")
    return (keep > 0).astype(np.float32)


class PixelSubset(ForwardOperator):
    """Any operator restricted to the measurement pixels where ``keep`` is true: ``diag(keep) A``.

    Its :meth:`expand` is the base class's least squares over the kept pixels; a voxel is
    known where it still reaches a kept pixel.
    """

    def __init__(self, operator: ForwardOperator, keep):
        self.parent = operator
        self.keep = check_keep(keep, operator.measurement_shape)
        self.mask, self.T = operator.mask, operator.T
        self.video_shape, self.measurement_shape = operator.video_shape, operator.measurement_shape

    def _forward(self, x):
        return like(self.keep, x) * self.parent.forward(x)

    def _adjoint(self, y):
        return self.parent.adjoint(like(self.keep, y) * y)

