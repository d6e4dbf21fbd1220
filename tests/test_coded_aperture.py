import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optics_sim.coded_aperture import (
    MaskConfig,
    coverage_map,
    kernel,
    make_mask,
    min_sq_distance_bruteforce,
    packing_density,
    sampling_statistics,
    spca_parameters,
)
from physics._validate import ParameterError


@settings(max_examples=40, deadline=None)
@given(
    T=st.integers(2, 40),
    rows=st.integers(1, 70),
    extra=st.integers(0, 70),
    lattice=st.sampled_from(["square", "diamond"]),
)
def test_spca_is_non_multiplexed(T, rows, extra, lattice):
    cols = T + extra  # at least one fully covered column
    aperture = make_mask(MaskConfig("spca", T, lattice), (rows, cols))
    cov = coverage_map(aperture.mask, T)
    assert np.all(cov[:, T - 1 : cols] == 1)
    assert math.gcd(aperture.info["beta"], T) == 1


@pytest.mark.parametrize(("T", "expected"), [(16, 6.0), (25, 9.0), (31, 10.0), (32, 11.0)])
def test_min_sq_distance_matches_notes(T, expected):
    params = spca_parameters(T)
    assert params["min_sq_distance"] == expected
    K = kernel(T, params["alpha"], params["beta"])
    assert min_sq_distance_bruteforce(K) == expected


def test_density_031_at_T16_both_lattices():
    for lattice in ("square", "diamond"):
        p = spca_parameters(16, lattice)
        assert round(p["density"], 2) == 0.31
    assert packing_density(16, 6.0) == pytest.approx(0.3137, abs=1e-4)


def test_search_is_exact_against_bruteforce_over_all_pairs():
    # The fast lattice search must equal enumerating every pair of kernel points.
    from optics_sim.coded_aperture import _min_sq_distance

    rng = np.random.default_rng(3)
    for _ in range(60):
        T = int(rng.integers(3, 18))
        a, b = (int(v) for v in rng.integers(1, T, size=2))
        for lattice in ("square", "diamond"):
            assert _min_sq_distance(T, a, b, lattice) == min_sq_distance_bruteforce(kernel(T, a, b), lattice)


def test_spca_maximises_over_coprime_pairs_and_is_deterministic():
    T = 12
    best = max(
        min_sq_distance_bruteforce(kernel(T, a, b)) for a in range(1, T) for b in range(1, T) if math.gcd(b, T) == 1
    )
    p = spca_parameters(T)
    assert p["min_sq_distance"] == best
    assert spca_parameters(T) == p


@pytest.mark.parametrize("T", [2, 7, 64, 128])
def test_any_T_builds(T):
    aperture = make_mask(MaskConfig("spca", T), (T + 3, 2 * T + 5))
    assert aperture.mask.shape == (T + 3, 2 * T + 5)
    assert set(np.unique(aperture.mask)) <= {0.0, 1.0}


@pytest.mark.parametrize("kind", ["random", "bernoulli"])
def test_baselines_transmittance_and_seed(kind):
    T = 16
    a = make_mask(MaskConfig(kind, T, seed=1), (256, 256))
    b = make_mask(MaskConfig(kind, T, seed=1), (256, 256))
    c = make_mask(MaskConfig(kind, T, seed=2), (256, 256))
    np.testing.assert_array_equal(a.mask, b.mask)
    assert not np.array_equal(a.mask, c.mask)
    tol = 0 if kind == "random" else 0.01
    assert abs(a.mask.mean() - 1 / T) <= tol + 1e-9
    stats = sampling_statistics(a.mask, T)
    assert stats["mutual_coherence"] == 1.0 and stats["fraction_multiplexed"] > 0.1


def test_spca_statistics_zero_coherence():
    stats = sampling_statistics(make_mask(MaskConfig("spca", 16), (64, 64)).mask, 16)
    assert stats["mutual_coherence"] == 0.0 and stats["fraction_single"] == 1.0


@pytest.mark.parametrize(("field", "value"), [("T", 1), ("T", 1000), ("kind", "magic"), ("lattice", "hex")])
def test_bad_mask_config_names_parameter(field, value):
    kwargs = {"kind": "spca", "T": 16, "lattice": "square"}
    kwargs[field] = value
    with pytest.raises(ParameterError, match=f"mask.{field}"):
        MaskConfig(**kwargs)


def _reference_search(T: int, lattice: str) -> tuple[int, int]:
    """The documented choice by enumeration: brute-force distances, then the spatial lattice, alpha, beta."""
    from optics_sim.coded_aperture import kernel_points

    def spatial(a, b):
        K = kernel(T, a, b)
        open_points = kernel_points(K, lattice)[(K == 1).ravel(), :2]
        tiled = np.concatenate([open_points + (dx * T, dy * T) for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
        d = ((open_points[:, None] - tiled[None]) ** 2).sum(-1)
        return float(d[d > 0].min())

    pairs = [(a, b) for a in range(1, T) for b in range(1, T) if math.gcd(b, T) == 1]
    dist = {p: min_sq_distance_bruteforce(kernel(T, *p), lattice) for p in pairs}
    top = max(dist.values())
    return min((p for p in pairs if dist[p] == top), key=lambda p: (-spatial(*p), p))


@pytest.mark.parametrize("lattice", ["square", "diamond"])
@pytest.mark.parametrize("T", [5, 8, 9, 12, 16])
def test_the_search_picks_the_documented_pair(T, lattice):
    p = spca_parameters(T, lattice)
    assert (p["alpha"], p["beta"]) == _reference_search(T, lattice)


def test_T_512_builds_and_the_baselines_report_their_own_statistics():
    spca = make_mask(MaskConfig("spca", 512), (512, 600)).info
    assert spca["min_sq_distance"] > 0 and math.gcd(spca["beta"], 512) == 1
    random = make_mask(MaskConfig("random", 16), (64, 64)).info
    assert "alpha" not in random and random["permuted_beta"] == spca_parameters(16)["beta"]
    own = make_mask(MaskConfig("random", 16), (16, 16)).mask
    assert random["min_sq_distance"] < spca_parameters(16)["min_sq_distance"]  # a permutation packs worse
    assert random["transmittance"] == pytest.approx(own.mean())
    bernoulli = make_mask(MaskConfig("bernoulli", 512), (64, 600)).info
    assert set(bernoulli) == {"transmittance"}
