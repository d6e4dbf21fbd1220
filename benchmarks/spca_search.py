"""Time of the exact SPCA search (eq. 3 over every (alpha, beta) with gcd(beta, T) = 1), per T and lattice.

Usage: ``python benchmarks/spca_search.py``. Prints a markdown table (seconds of a cold
search, the pair found, its minimum squared distance and the number of tied pairs).
"""

from __future__ import annotations

import time

from _common import machine_line, no_options

from optics_sim import coded_aperture

TS = (16, 31, 64, 128, 256, 509, 512)  # 509: a prime, whose beta may be any of 1..508


def main() -> None:
    no_options(__doc__)
    print(machine_line())
    print("\n| T | lattice | seconds | alpha | beta | min sq. distance | ties |")
    print("|---|---|---|---|---|---|---|")
    for T in TS:
        for lattice in ("square", "diamond"):
            coded_aperture._spca_search.cache_clear()
            coded_aperture._offsets.cache_clear()
            start = time.perf_counter()
            p = coded_aperture.spca_parameters(T, lattice)
            seconds = time.perf_counter() - start
            print(f"| {T} | {lattice} | {seconds:.3f} | {p['alpha']} | {p['beta']} | {p['min_sq_distance']:g} | "
                  f"{p['ties']} |")


if __name__ == "__main__":
    main()
