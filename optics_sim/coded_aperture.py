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

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from physics._validate import ParameterError, check_choice, check_int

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
def _offsets(T: int, lattice: str) -> list[tuple[int, int, float]]:
    """Displacements (dy, dx, planar squared distance) between kernel points, nearest first.

    Each unordered pair is listed once (dy > 0, or dy = 0 and dx > 0). On a diamond
    lattice an odd dy gives two planar distances, one per parity of the start row;
    both are listed with ``dx`` and the start-row parity encoded in the sign convention
    of :func:`_min_sq_distance`.
    """
    out = []
    for dy in range(T):
        for dx in range(-(T - 1), T):
            if dy == 0 and dx <= 0:
                continue
            if lattice == "diamond" and dy % 2 == 1:
                # Start row even: the second point's row is odd, shifted by -0.5.
                out.append((dy, dx, 0, (dx - 0.5) ** 2 + dy * dy))
                out.append((dy, dx, 1, (dx + 0.5) ** 2 + dy * dy))
            else:
                out.append((dy, dx, -1, float(dx * dx + dy * dy)))
    out.sort(key=lambda o: o[3])
    return out


def _min_sq_distance(T: int, alpha: int, beta: int, lattice: str) -> float:
    """Exact minimum squared distance of the kernel points, using the structure of K.

    For a displacement (dy, dx) between two kernel points the value difference is
    ``r = (alpha dy + beta dx) mod T`` or ``r - T``, depending on the residue
    ``s = (alpha y + beta x) mod T`` of the first point: ``r`` needs some valid
    ``s < T - r``, ``r - T`` some ``s >= T - r``. Displacements are visited nearest
    first, so the search stops once the planar distance alone cannot improve.
    """
    best = math.inf
    for dy, dx, parity, planar in _offsets(T, lattice):
        if planar >= best:
            break
        r = (alpha * dy + beta * dx) % T
        if planar + min(r, T - r) ** 2 >= best:
            continue
        y0 = np.arange(0 if parity < 1 else 1, T - dy, 1 if parity < 0 else 2)
        x0 = np.arange(max(0, -dx), T - max(0, dx))
        if y0.size == 0 or x0.size == 0:
            continue
        s = (alpha * y0[:, None] + beta * x0[None, :]) % T
        if s.min() < T - r:
            best = min(best, planar + r * r)
        if s.max() >= T - r:
            best = min(best, planar + (T - r) ** 2)
    return best


@lru_cache(maxsize=256)
def _spca_search(T: int, lattice: str) -> tuple[int, int, float, int]:
    candidates = []
    for beta in range(1, T):
        if math.gcd(beta, T) != 1:
            continue
        for alpha in range(1, T):
            d = _min_sq_distance(T, alpha, beta, lattice)
            candidates.append((d, alpha, beta))
    top = max(c[0] for c in candidates)
    ties = [(a, b) for d, a, b in candidates if d == top]
    ranked = sorted(ties, key=lambda ab: (-_lattice_min_sq_distance(T, ab[0], ab[1], lattice), ab))
    alpha, beta = ranked[0]
    return alpha, beta, top, len(ties)


def _lattice_min_sq_distance(T: int, alpha: int, beta: int, lattice: str) -> float:
    """Minimum squared 2-D distance between open pixels of the tiled mask (one frame's samples)."""
    dy, dx = np.meshgrid(np.arange(0, T + 1), np.arange(-T, T + 1), indexing="ij")
    keep = ((dy > 0) | (dx > 0)) & ((alpha * dy + beta * dx) % T == 0)
    dy, dx = dy[keep].astype(np.float64), dx[keep].astype(np.float64)
    planar = dx * dx + dy * dy
    if lattice == "diamond":
        odd = dy % 2 == 1
        planar[odd] = np.minimum((dx[odd] + 0.5) ** 2, (dx[odd] - 0.5) ** 2) + dy[odd] ** 2
    return float(planar.min())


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
        "spatial_min_sq_distance": float(_lattice_min_sq_distance(T, alpha, beta, lattice)),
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


def make_mask(config: MaskConfig, shape: tuple[int, int]) -> CodedAperture:
    """Build the coded aperture of ``config`` on an ``(H, W)`` DMD region."""
    H = check_int("size[0]", shape[0], low=1)
    W = check_int("size[1]", shape[1], low=1)
    T = config.T
    params = spca_parameters(T, config.lattice)
    K = kernel(T, params["alpha"], params["beta"])
    rng = np.random.default_rng(config.seed)
    if config.kind == "spca":
        mask = tile(K, (H, W)) == 1
    elif config.kind == "random":
        mask = tile(rng.permutation(K.ravel()).reshape(K.shape), (H, W)) == 1
    elif config.kind == "bernoulli":
        mask = rng.random((H, W)) < 1.0 / T
    else:  # pragma: no cover - MaskConfig validates kind
        raise ParameterError("mask.kind", config.kind, "one of " + ", ".join(KINDS))
    mask = mask.astype(np.float32)
    info = dict(params)
    if config.kind != "spca":
        # The random baselines are not packings; report the permuted kernel's own distance.
        info.pop("ties")
        info.pop("spatial_min_sq_distance")
    info["transmittance"] = float(mask.mean())
    return CodedAperture(mask=mask, config=config, info=info)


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
