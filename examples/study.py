"""A sensitivity study from Python: NNI and GAP-TV against read-out noise and T, ideal model.

Run: ``python examples/study.py --out study_out``; then ``optics-sim plot study_out``.
"""

from __future__ import annotations

import argparse

from optics_sim.study import parse_study, run_study
from optics_sim.study.plots import plot_study


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--size", type=int, default=64)
    args = parser.parse_args(argv)
    study = parse_study({
        "study": {"name": "noise_and_T"},
        "base": {"model": "ideal", "scene": {"name": "spinner", "rows": args.size, "cols": args.size}},
        "methods": ["nni", "gaptv"],
        "axes": {"noise.sigma": [0.0, 0.02], "mask.T": [8, 16]},
    })
    summary = run_study(study, args.out, workers=1, progress=False)
    print(f"{summary['ok']} of {summary['points']} points -> {summary['results']}")
    for path in plot_study(args.out):
        print(path)
    return summary


if __name__ == "__main__":
    main()
