"""Coded apertures for COSUP: the sphere-packing design (SPCA, eqs. 2-5) and baselines.

The SPCA kernel of one T x T block is ``K[w, h] = ((alpha * w + beta * h) mod T) + 1``
(w the row, h the column); the DMD shows ``C = (tile(K) == 1)``. The galvo shears the
coded frames along columns by one DMD pixel per frame, so a sensor pixel of row m
receives one sample from each open pixel among T consecutive columns; that is exactly
one sample (non-multiplexed) if and only if ``gcd(beta, T) = 1``.

(alpha, beta) maximise the minimum pairwise squared distance between the kernel points
``(x, y, K(x, y))`` (eq. 3); x, y are the pixel coordinates, with the odd rows displaced
by half a unit for a diamond DMD. Many pairs tie; the tie-break is documented in
:func:`spca_parameters`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np

from physics._validate import ParameterError, check_choice, check_int, parse_size

from . import io

KINDS = ("spca", "random", "bernoulli")
LATTICES = ("square", "diamond")
T_MAX = 512


@dataclass(frozen=True)
class MaskConfig:
    """Which coded aperture to build.

    Attributes
    ----------
    kind : {'spca', 'random', 'bernoulli'}
        ``spca``: the sphere-packing design. ``random``: the SPCA kernel's T^2 entries
        randomly permuted, then tiled (exactly 1/T open, multiplexed). ``bernoulli``:
        i.i.d. open with probability 1/T.
    T : int
        Number of frames (2 to 512).
    lattice : {'square', 'diamond'}
        DMD pixel arrangement used in the sphere-packing distance (eq. 3).
    seed : int
        Seed of the random baselines.
    """

    kind: Literal["spca", "random", "bernoulli"] = "spca"
    T: int = 31
    lattice: Literal["square", "diamond"] = "square"
    seed: int = 0

    def __post_init__(self):
        check_choice("mask.kind", self.kind, KINDS)
        check_int("mask.T", self.T, low=2, high=T_MAX)
        check_choice("mask.lattice", self.lattice, LATTICES)
        check_int("mask.seed", self.seed, low=0)


def kernel(T: int, alpha: int, beta: int) -> np.ndarray:
    """Return the SPCA kernel ``K`` (eq. 2), shape ``(T, T)``, values 1..T.

    Parameters
    ----------
    T : int
        Number of frames.
    alpha, beta : int
        Row and column multipliers, 1 <= alpha, beta <= T - 1.
    """
    T = check_int("T", T, low=2, high=T_MAX)
    alpha = check_int("alpha", alpha, low=1, high=T - 1)
    beta = check_int("beta", beta, low=1, high=T - 1)
    w, h = np.meshgrid(np.arange(T), np.arange(T), indexing="ij")
    return ((alpha * w + beta * h) % T + 1).astype(np.int32)


def kernel_points(K: np.ndarray, lattice: str = "square") -> np.ndarray:
    """Return the 3-D sphere centres ``(x, y, K)`` of a kernel, shape ``(T * T, 3)``.

    x is the column, y the row; a diamond lattice shifts odd rows by -0.5 in x.
    """
    check_choice("lattice", lattice, LATTICES)
    rows, cols = np.meshgrid(np.arange(K.shape[0]), np.arange(K.shape[1]), indexing="ij")
    x = cols.astype(np.float64)
    if lattice == "diamond":
        x = x - 0.5 * (rows % 2)
    return np.stack([x.ravel(), rows.ravel().astype(np.float64), K.ravel().astype(np.float64)], axis=1)


def min_sq_distance_bruteforce(K: np.ndarray, lattice: str = "square") -> float:
    """Minimum pairwise squared distance of the kernel points by enumerating all pairs (eq. 3)."""
    p = kernel_points(K, lattice)
    d = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    d[np.diag_indices_from(d)] = np.inf
    return float(d.min())


@lru_cache(maxsize=64)
def _offsets(T: int, lattice: str) -> tuple[np.ndarray, ...]:
    """Displacements ``(dy, dx, parity, planar)`` between kernel points, nearest first.

    Each unordered pair is listed once (dy > 0, or dy = 0 and dx > 0); ``planar`` is the
    squared distance in the DMD plane. On a diamond lattice an odd dy gives two planar
    distances, one per parity of the start row (0: even start row, the other point's row
    shifted by -0.5; 1: odd start row); ``parity`` is -1 where the start row does not matter.
    """
    dy, dx = np.meshgrid(np.arange(T), np.arange(-(T - 1), T), indexing="ij")
    keep = (dy > 0) | (dx > 0)
    dy, dx = dy[keep], dx[keep]
    if lattice == "diamond":
        odd = dy % 2 == 1
        ey, ex, oy, ox = dy[~odd], dx[~odd], dy[odd], dx[odd]
        dy, dx = np.concatenate([ey, oy, oy]), np.concatenate([ex, ox, ox])
        parity = np.concatenate([np.full(ey.size, -1), np.zeros(oy.size, np.int64), np.ones(oy.size, np.int64)])
        planar = np.concatenate([(ex * ex + ey * ey).astype(np.float64), (ox - 0.5) ** 2 + oy * oy,
                                 (ox + 0.5) ** 2 + oy * oy])
    else:
        parity = np.full(dy.size, -1)
        planar = (dx * dx + dy * dy).astype(np.float64)
    order = np.argsort(planar, kind="stable")
    return dy[order], dx[order], parity[order], planar[order]


def _value_differences(T: int, alpha: int, beta: int, dy: int, dx: int, parity: int) -> tuple[bool, bool]:
    """Whether the value difference ``r`` and ``r - T`` occur for displacement (dy, dx), by enumeration.

    ``r = (alpha dy + beta dx) mod T``; a start point with residue ``s = (alpha y + beta x)
    mod T`` below ``T - r`` gives ``r``, one at or above it gives ``r - T``.
    """
    r = (alpha * dy + beta * dx) % T
    y0 = np.arange(0 if parity < 1 else 1, T - dy, 1 if parity < 0 else 2)
    x0 = np.arange(max(0, -dx), T - max(0, dx))
    if y0.size == 0 or x0.size == 0:
        return False, False
    s = (alpha * y0[:, None] + beta * x0[None, :]) % T
    return bool(s.min() < T - r), bool(s.max() >= T - r)


def _min_sq_distances(T: int, alphas: np.ndarray, betas: np.ndarray, lattice: str) -> np.ndarray:
    """Exact minimum squared distance of the kernel points (eq. 3) of every pair ``(alphas[k], betas[k])``.

    Distances depend only on the displacement (dy, dx) between two points: the planar
    part, plus the square of the value difference ``r`` or ``r - T`` with
    ``r = (alpha dy + beta dx) mod T``. Displacements are visited nearest first, for all
    pairs at once, and a pair drops out once the planar distance alone cannot improve its
    minimum. The nearer of the two value differences always occurs when
    ``T - |dx| > min(r, T - r)``: the ``T - |dx|`` start columns of one row give as many
    distinct residues when ``gcd(beta, T) = 1``, more than fit in the ``min(r, T - r)``
    residues that exclude it; other cases (and other betas) are enumerated.
    """
    alphas = np.asarray(alphas, np.int64)
    betas = np.asarray(betas, np.int64)
    best = np.full(alphas.size, np.inf)
    for dy, dx, parity, planar in zip(*_offsets(T, lattice), strict=True):
        active = np.flatnonzero(planar < best)
        if active.size == 0:
            break
        if T - dy <= (0 if parity < 1 else 1):
            continue
        r = (alphas[active] * dy + betas[active] * dx) % T
        near = np.minimum(r, T - r)
        sure = (T - abs(dx) > near) & (np.gcd(betas[active], T) == 1)
        best[active[sure]] = np.minimum(best[active[sure]], planar + near[sure] ** 2)
        for k, rk in zip(active[~sure], r[~sure], strict=True):
            has_r, has_r_minus_t = _value_differences(T, int(alphas[k]), int(betas[k]), int(dy), int(dx),
                                                       int(parity))
            if has_r:
                best[k] = min(best[k], planar + int(rk) ** 2)
            if has_r_minus_t:
                best[k] = min(best[k], planar + (T - int(rk)) ** 2)
    return best


def _min_sq_distance(T: int, alpha: int, beta: int, lattice: str) -> float:
    """Exact minimum squared distance of the kernel points of one pair (see :func:`_min_sq_distances`)."""
    return float(_min_sq_distances(T, np.array([alpha]), np.array([beta]), lattice)[0])


@lru_cache(maxsize=256)
def _spca_search(T: int, lattice: str) -> tuple[int, int, float, int]:
    betas = np.array([b for b in range(1, T) if math.gcd(b, T) == 1], np.int64)
    alpha_grid, beta_grid = np.meshgrid(np.arange(1, T, dtype=np.int64), betas, indexing="ij")
    alphas, betas = alpha_grid.ravel(), beta_grid.ravel()
    distance = _min_sq_distances(T, alphas, betas, lattice)
    top = distance.max()
    ties = np.flatnonzero(distance == top)
    spatial = _lattice_min_sq_distances(T, alphas[ties], betas[ties], lattice)
    winner = ties[np.lexsort((betas[ties], alphas[ties], -spatial))[0]]
    return int(alphas[winner]), int(betas[winner]), float(top), int(ties.size)


def _lattice_min_sq_distances(T: int, alphas: np.ndarray, betas: np.ndarray, lattice: str) -> np.ndarray:
    """Minimum squared 2-D distance between open pixels of the tiled mask (one frame's samples), per pair.

    Open pixels differ by the displacements with ``alpha dy + beta dx = 0 (mod T)``; the
    nearest such displacement of each pair is found by visiting them nearest first.
    """
    dy, dx = np.meshgrid(np.arange(0, T + 1), np.arange(-T, T + 1), indexing="ij")
    keep = (dy > 0) | (dx > 0)
    dy, dx = dy[keep].astype(np.int64), dx[keep].astype(np.int64)
    planar = (dx * dx + dy * dy).astype(np.float64)
    if lattice == "diamond":
        odd = dy % 2 == 1
        planar[odd] = np.minimum((dx[odd] + 0.5) ** 2, (dx[odd] - 0.5) ** 2) + dy[odd] ** 2
    order = np.argsort(planar, kind="stable")
    out = np.full(len(alphas), np.inf)
    todo = np.arange(len(alphas))
    for a, b, p in zip(dy[order], dx[order], planar[order], strict=True):
        hit = (alphas[todo] * a + betas[todo] * b) % T == 0
        out[todo[hit]] = p
        todo = todo[~hit]
        if todo.size == 0:
            break
    return out


def spca_parameters(T: int, lattice: str = "square") -> dict:
    """Choose (alpha, beta) for an SPCA of T frames (eq. 3).

    Among pairs with ``gcd(beta, T) = 1`` (non-multiplexed sampling), maximise the
    minimum pairwise squared distance of the kernel points. Tie-break, in order:
    (1) the largest minimum 2-D distance between open pixels of one frame (the spatial
    sample lattice that interpolation sees is as even as possible), (2) the smallest
    alpha, then (3) the smallest beta.

    Returns
    -------
    dict
        ``alpha``, ``beta``, ``min_sq_distance``, ``ties`` (number of maximising pairs),
        ``spatial_min_sq_distance`` and ``density`` (see :func:`packing_density`).
    """
    T = check_int("T", T, low=2, high=T_MAX)
    check_choice("lattice", lattice, LATTICES)
    alpha, beta, dmin, ties = _spca_search(T, lattice)
    return {
        "alpha": alpha,
        "beta": beta,
        "min_sq_distance": float(dmin),
        "ties": ties,
        "spatial_min_sq_distance": float(_lattice_min_sq_distances(T, np.array([alpha]), np.array([beta]),
                                                                   lattice)[0]),
        "density": packing_density(T, dmin),
    }


def packing_density(T: int, min_sq_distance: float) -> float:
    """Sphere-packing density of a T x T kernel.

    ``rho = 4 V pi r^3 / (3 (sqrt(V) + 2 r)^3)`` with ``V = T^2`` spheres of radius
    ``r = sqrt(min_sq_distance) / 2`` in a cube of side ``sqrt(V) + 2 r``; this reading
    of the paper's formula reproduces its 0.31 for T = 16.
    """
    V = T * T
    r = math.sqrt(min_sq_distance) / 2.0
    return 4.0 * V * math.pi * r**3 / (3.0 * (math.sqrt(V) + 2.0 * r) ** 3)


def tile(K: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Kronecker-tile a T x T kernel over ``shape`` (eq. 4), cropping when not a multiple of T."""
    reps = (-(-shape[0] // K.shape[0]), -(-shape[1] // K.shape[1]))
    return np.kron(np.ones(reps, dtype=K.dtype), K)[: shape[0], : shape[1]]


@dataclass(frozen=True)
class CodedAperture:
    """A binary coded aperture and how it was made.

    Attributes
    ----------
    mask : (H, W) ndarray of float32
        1 where the DMD mirror is on.
    config : MaskConfig
    info : dict
        ``alpha``, ``beta``, ``min_sq_distance``, ``density`` (SPCA-derived kernels),
        and ``transmittance`` (the open fraction).
    """

    mask: np.ndarray
    config: MaskConfig
    info: dict


MAX_SIDE = 16384
"""The largest DMD region side (pixels) a mask is built for: four times a DLP7000's 1024 x 768."""


def make_mask(config: MaskConfig, shape: tuple[int, int]) -> CodedAperture:
    """Build the coded aperture of ``config`` on an ``(H, W)`` DMD region (or ``"HxW"``, or one int).

    ``info`` describes the mask built: the SPCA's parameters (:func:`spca_parameters`);
    for ``random`` the SPCA kernel it permutes (``permuted_alpha``, ``permuted_beta``)
    and the permuted kernel's own ``min_sq_distance`` and ``density``; for ``bernoulli``
    (no kernel) only the ``transmittance``, which every kind reports.
    """
    H, W = parse_size("size", shape)
    T = config.T
    if max(H, W) > MAX_SIDE:
        raise ParameterError("size", (H, W), f"at most {MAX_SIDE} pixels a side (a DMD region)")
    rng = np.random.default_rng(config.seed)
    if config.kind == "bernoulli":
        mask, info = rng.random((H, W)) < 1.0 / T, {}
    else:
        params = spca_parameters(T, config.lattice)
        K = kernel(T, params["alpha"], params["beta"])
        if config.kind == "spca":
            mask, info = tile(K, (H, W)) == 1, params
        else:
            permuted = rng.permutation(K.ravel()).reshape(K.shape)
            own = _kernel_min_sq_distance(permuted, config.lattice)
            mask = tile(permuted, (H, W)) == 1
            info = {"permuted_alpha": params["alpha"], "permuted_beta": params["beta"], "min_sq_distance": own,
                    "density": packing_density(T, own)}
    mask = mask.astype(np.float32)
    return CodedAperture(mask=mask, config=config, info={**info, "transmittance": float(mask.mean())})


def _kernel_min_sq_distance(K: np.ndarray, lattice: str) -> float:
    """Minimum pairwise squared distance of any kernel's points (eq. 3), by a k-d tree."""
    from scipy.spatial import cKDTree

    points = kernel_points(K, lattice)
    distance, _ = cKDTree(points).query(points, k=2)
    # squared distances are multiples of 1/4 (half-pixel diamond shift): undo the square root's rounding
    return round(4.0 * float(np.min(distance[:, 1])) ** 2) / 4.0


def coverage_map(mask: np.ndarray, T: int, shear_px: int = 1) -> np.ndarray:
    """Number of scene samples each sensor pixel receives (Fig. 3b/3d).

    Parameters
    ----------
    mask : (H, W) array
    T : int
        Number of frames.
    shear_px : int
        Columns moved per frame.

    Returns
    -------
    (H, W + (T - 1) * shear_px) ndarray of int32
    """
    mask = np.asarray(mask) > 0
    H, W = mask.shape
    out = np.zeros((H, W + (T - 1) * shear_px), np.int32)
    for k in range(T):
        out[:, k * shear_px : k * shear_px + W] += mask
    return out


def sampling_statistics(mask: np.ndarray, T: int, shear_px: int = 1) -> dict:
    """Multiplexing figures of a mask over the fully covered sensor columns.

    The fully covered region is the sensor columns that every frame reaches,
    ``[(T - 1) * shear_px, W)``.

    Returns
    -------
    dict
        ``mutual_coherence``: the largest normalised inner product of two distinct
        non-zero columns of the sensing matrix (1 as soon as two samples share a sensor
        pixel, 0 for a non-multiplexed design); ``fraction_single``, ``fraction_empty``,
        ``fraction_multiplexed``: shares of sensor pixels with one, no, or several
        samples; ``mean_samples``, ``max_samples``; ``gram_offdiag``: the sum over pixels
        of c (c - 1) divided by the number of samples (0 without multiplexing).
    """
    cov = coverage_map(mask, T, shear_px)
    W = np.asarray(mask).shape[1]
    region = cov[:, (T - 1) * shear_px : W]
    if region.size == 0:
        raise ParameterError(
            "mask", np.asarray(mask), f"needs more than (T - 1) * shear_px = {(T - 1) * shear_px} columns"
        )
    samples = max(int(region.sum()), 1)
    return {
        "mutual_coherence": float(region.max() > 1),
        "fraction_single": float(np.mean(region == 1)),
        "fraction_empty": float(np.mean(region == 0)),
        "fraction_multiplexed": float(np.mean(region > 1)),
        "mean_samples": float(region.mean()),
        "max_samples": int(region.max()),
        "gram_offdiag": float((region * (region - 1)).sum() / samples),
    }


def load_mask(path: str | Path) -> np.ndarray:
    """Read a coded aperture from ``.npy`` (transmissions in [0, 1]) or a PNG (non-zero = open)."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError("mask", str(path), "no such file")
    raw = io.read_array("mask", path)
    if raw.dtype.kind not in "biuf":
        raise ParameterError("mask", str(path), f"expected numbers, got dtype {raw.dtype}")
    if path.suffix.lower() == ".npy":
        mask = raw.astype(np.float32)
    else:
        mask = (raw[..., 0] if raw.ndim == 3 else raw) > 0
    if mask.ndim != 2:
        raise ParameterError("mask", str(path), f"expected a 2-D mask, got shape {mask.shape}")
    mask = mask.astype(np.float32)
    if not np.all(np.isfinite(mask)) or mask.min(initial=0.0) < 0 or mask.max(initial=0.0) > 1:
        # a 0/255 array read as transmissions scaled the reconstruction down 255 times (9 dB)
        raise ParameterError("mask", str(path), f"finite transmissions in [0, 1] (this one spans "
                             f"[{mask.min(initial=0.0):.4g}, {mask.max(initial=0.0):.4g}]; an 8-bit image's 0/255 "
                             "belongs in a PNG, where non-zero is open)")
    return mask


def mask_identity(mask: np.ndarray) -> str:
    """SHA-256 of a mask's on/off state and shape: the same for its PNG and NPY files."""
    on = np.ascontiguousarray(np.asarray(mask) > 0)
    return hashlib.sha256(f"{on.shape}".encode() + np.packbits(on).tobytes()).hexdigest()
