"""Total-variation denoising (Chambolle's projection algorithm), batched over frames in torch.

The iteration is scikit-image's ``denoise_tv_chambolle`` (same step ``tau``, same
returned iterate) with a fixed number of iterations, run in float32 on a whole video
at once: ``space_time=False`` denoises every frame in 2-D (scikit-image with
``channel_axis=0``), ``space_time=True`` adds the temporal difference, weighted by
``temporal_weight`` (1 gives scikit-image's 3-D TV).
"""

from __future__ import annotations

import numpy as np
import torch

from physics._validate import ParameterError, check_int, check_positive


def _gradient(
    u: torch.Tensor, axes: tuple[int, ...], scales: tuple[float, ...], out: torch.Tensor | None = None
) -> torch.Tensor:
    """Forward differences of ``u`` (T, H, W) along ``axes``, 0 at the far edge.

    Returns (len(axes), T, H, W), written into ``out`` when given (its far-edge
    entries must already be 0).
    """
    g = u.new_zeros((len(axes),) + u.shape) if out is None else out
    for i, (ax, s) in enumerate(zip(axes, scales, strict=True)):
        n = u.shape[ax]
        part = g[i].narrow(ax, 0, n - 1)
        torch.sub(u.narrow(ax, 1, n - 1), u.narrow(ax, 0, n - 1), out=part)
        if s != 1.0:
            part.mul_(s)
    return g


def _neg_divergence(p: torch.Tensor, axes: tuple[int, ...], scales: tuple[float, ...],
                    out: torch.Tensor | None = None) -> torch.Tensor:
    """``-div p`` (T, H, W): the adjoint of :func:`_gradient` applied to ``p``, written into
    ``out`` when given."""
    d = torch.zeros_like(p[0]) if out is None else out.zero_()
    for i, (ax, s) in enumerate(zip(axes, scales, strict=True)):
        n = p.shape[ax + 1]
        q = p[i] if s == 1.0 else s * p[i]
        d.sub_(q)
        d.narrow(ax, 1, n - 1).add_(q.narrow(ax, 0, n - 1))
    return d


def _magnitude(g: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """Pointwise Euclidean norm over the first axis (avoids the slow reduction kernels),
    written into ``out`` when given."""
    if g.shape[0] == 2:
        return torch.hypot(g[0], g[1], out=out)
    m = torch.mul(g[0], g[0], out=out)
    for gi in g[1:]:
        m.addcmul_(gi, gi)
    return m.sqrt_()


def tv_norm(video, *, space_time: bool = False, temporal_weight: float = 1.0) -> float:
    """Isotropic TV of ``video`` (T, H, W), array or tensor: the sum over voxels of the gradient magnitude."""
    u = video if isinstance(video, torch.Tensor) else torch.as_tensor(np.asarray(video, dtype=np.float32))
    axes, scales = _axes(space_time, temporal_weight)
    return float(_magnitude(_gradient(u, axes, scales)).sum())


def _axes(space_time: bool, temporal_weight: float) -> tuple[tuple[int, ...], tuple[float, ...]]:
    if space_time:
        return (0, 1, 2), (float(temporal_weight), 1.0, 1.0)
    return (1, 2), (1.0, 1.0)


def tv_dual(video: torch.Tensor, *, space_time: bool = False) -> torch.Tensor:
    """A zero dual variable for :func:`denoise_tv` of videos shaped like ``video`` (T, H, W)."""
    return video.new_zeros((3 if space_time else 2,) + tuple(video.shape))


def denoise_tv(video, weight: float, *, n_iter: int = 5, space_time: bool = False, temporal_weight: float = 1.0,
               dual: torch.Tensor | None = None, return_tv: bool = False):
    """Chambolle TV denoising of a video.

    Solves ``min_u ||u - f||^2 / 2 + weight * TV(u)`` approximately.

    Parameters
    ----------
    video : (T, H, W) ndarray or torch tensor
        The noisy video ``f``; a tensor comes back as a tensor, an array as an array.
    weight : float
        TV weight (> 0), in the units of the video's values.
    n_iter : int
        Fixed number of Chambolle iterations (>= 1).
    space_time : bool
        Include the difference between consecutive frames.
    temporal_weight : float
        Scale of the temporal difference relative to the spatial ones (> 0).
    dual : (A, T, H, W) tensor or None
        Chambolle's dual variable to start from and update in place (``A`` = 3 with
        ``space_time``, else 2), from :func:`tv_dual`: a sequence of denoisings of slowly
        changing videos with one weight (a proximal method's steps) then refines one
        solution instead of restarting from zero each time. None: start from zero.
    return_tv : bool
        Also return the TV of the result (:func:`tv_norm`'s value, from the gradient that
        the last step computes anyway).

    Returns
    -------
    (T, H, W) ndarray of float32 or tensor
        With ``return_tv``, a pair ``(video, tv)``, ``tv`` a float.
    """
    weight = check_positive("weight", weight)
    n_iter = check_int("n_iter", n_iter, low=1)
    temporal_weight = check_positive("temporal_weight", temporal_weight)
    is_tensor = isinstance(video, torch.Tensor)
    f = video if is_tensor else torch.as_tensor(np.asarray(video, dtype=np.float32))
    axes, scales = _axes(space_time, temporal_weight)
    tau = 1.0 / (2.0 * len(axes))
    p = f.new_zeros((len(axes),) + f.shape) if dual is None else dual
    if p.shape != (len(axes),) + f.shape:
        raise ParameterError("dual", tuple(p.shape), f"shape {(len(axes),) + tuple(f.shape)} (tv_dual)")
    # Buffers written in place: a fresh (T, H, W) tensor per operation cost a page fault per
    # 4 KiB and took half the time of a 714 x 574 x 31 denoise.
    g, divergence, magnitude = torch.zeros_like(p), torch.empty_like(f), torch.empty_like(f)
    out = f
    with torch.no_grad():
        for i in range(n_iter):
            if i > 0 or dual is not None:
                out = torch.add(f, _neg_divergence(p, axes, scales, out=divergence), out=None if out is f else out)
            _gradient(out, axes, scales, out=g)
            _magnitude(g, out=magnitude)
            if return_tv and i == n_iter - 1:
                tv = float(magnitude.sum())
            p.add_(g, alpha=-tau).div_(magnitude.mul_(tau / weight).add_(1.0))
    out = out if is_tensor else out.numpy()
    return (out, tv) if return_tv else out
