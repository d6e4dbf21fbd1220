"""The scene suite: every method on scenes of distinct motions, none of which any method was tuned on.

Scenes (256 x 256): the three CACTI videos, photographs that scikit-image ships moved by
translation, rotation, zoom, deformation, fast translation, flashing and occlusion
(:mod:`scenes.photo`), and procedural scenes (a propagating lightning front, a rotating
fan, a smooth moving disc, static blocks). Ideal model (eq. 1), noise-free, SPCA, T = 16
and 31, default options. Prints a markdown table of PSNR (dB) per scene and the mean, and
SSIM and seconds per method, then for ``auto`` what it chose, its distance to the best
fixed method and the rank correlation of its candidates' held-out errors with their true
errors; results are merged into ``--results`` (JSON), so runs can be split.

Usage: ``python benchmarks/suite.py [--methods nni,cubic,...] [--T 16,31] [--scenes ...]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from _common import machine_line, machines

import scenes
from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from reconstruct import reconstruct, video_metrics

METHODS = ["nni", "cubic", "motion", "gaptv", "gaptv-motion", "inr", "inr-physics", "auto"]
# table columns that are a registered method with other options
VARIANTS = {"gaptv-motion": ("gaptv", {"anchor": "motion"})}
# auto's candidates by their column here (its default CANDIDATES)
CANDIDATE_COLUMNS = {("cubic", "{}"): "cubic", ("motion", "{}"): "motion", ("gaptv", "{}"): "gaptv",
                     ("gaptv", '{"anchor": "motion"}'): "gaptv-motion", ("inr", "{}"): "inr",
                     ("inr-physics", "{}"): "inr-physics"}
# name -> (scene, options): distinct motions, textures and intensities
SUITE = {
    "drop40": ("cacti:drop40", {}),
    "runner40": ("cacti:runner40", {}),
    "traffic48": ("cacti:traffic48", {}),
    "pan": ("photo", {"image": "camera", "motion": "pan", "speed": 1.0}),
    "fast pan": ("photo", {"image": "grass", "motion": "pan", "speed": 3.0}),
    "rotation": ("photo", {"image": "astronaut", "motion": "rotate", "speed": 1.0}),
    "zoom": ("photo", {"image": "coffee", "motion": "zoom", "speed": 0.01}),
    "deformation": ("photo", {"image": "brick", "motion": "deform", "speed": 3.0}),
    "flash": ("photo", {"image": "moon", "motion": "flash", "speed": 0.6}),
    "occlusion": ("photo", {"image": "coins", "motion": "occlusion", "speed": 4.0}),
    "lightning": ("lightning", {}),
    "fan": ("fan", {}),
    "disc": ("moving_disc", {}),
    "static": ("static_blocks", {}),
}
SIZE = 256


def run_case(name: str, T: int, column: str) -> dict:
    scene, options = SUITE[name]
    video = scenes.load_scene(scene, size=SIZE, frames=T, **options)
    operator = StreakOperator(make_mask(MaskConfig("spca", T), video.shape[1:]).mask, T)
    y = operator.forward(video)
    method, fixed = VARIANTS.get(column, (column, {}))
    start = time.perf_counter()
    result = reconstruct(y, operator, method, **fixed)
    seconds = time.perf_counter() - start
    metrics = video_metrics(video, result.video)
    out = {"psnr_db": metrics["psnr_db"], "ssim": metrics["ssim"], "seconds": seconds}
    if method == "auto":
        choice = result.info["choice"]
        out["choice"] = (" + ".join(f"{_column(m)} {m['weight']:.2f}" for m in choice["members"])
                         if choice["method"] == "blend" else _column(choice))
        out["holdout"] = {_column(c): c["holdout_rmse"] for c in result.info["holdout"]}
    return out


def _column(entry: dict) -> str:
    """The table column of one of auto's candidates."""
    return CANDIDATE_COLUMNS[(entry["method"], json.dumps(entry["options"], sort_keys=True))]


def _spearman(a, b) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def validation_report(runs: dict, Ts: list[int], names: list[str]) -> str:
    """How auto chose, how far it is from the best fixed method, and how held-out error ranks the candidates."""
    lines = ["\n| T | scene | auto chose | auto PSNR | best fixed | auto - best | rank corr. (held-out vs true) |",
             "|---|---|---|---|---|---|---|"]
    correlations = []
    for T in Ts:
        for name in names:
            auto = runs.get(f"{name}|{T}|auto")
            fixed = {m: runs[f"{name}|{T}|{m}"]["psnr_db"] for m in METHODS
                     if m != "auto" and f"{name}|{T}|{m}" in runs}
            if auto is None or not fixed:
                continue
            best = max(fixed, key=fixed.get)
            cols = [c for c in auto["holdout"] if c in fixed]
            rho = _spearman([auto["holdout"][c] for c in cols], [-fixed[c] for c in cols])
            correlations.append(rho)
            lines.append(f"| {T} | {name} | {auto['choice']} | {auto['psnr_db']:.2f} | {best} {fixed[best]:.2f} | "
                         f"{auto['psnr_db'] - fixed[best]:+.2f} | {rho:+.2f} |")
    if correlations:
        lines.append(f"\nmean Spearman rank correlation of held-out error and true error over the candidates: "
                     f"{np.mean(correlations):+.2f} ({len(correlations)} cases)")
    return "\n".join(lines)


def table(runs: dict, methods: list[str], Ts: list[int], names: list[str]) -> str:
    lines = []
    for T in Ts:
        lines.append(f"\nT = {T}, SPCA, PSNR (dB):\n")
        lines.append("| scene | " + " | ".join(methods) + " |")
        lines.append("|---" * (len(methods) + 1) + "|")
        for name in names:
            cells = [runs.get(f"{name}|{T}|{m}") for m in methods]
            best = max((c["psnr_db"] for c in cells if c), default=None)
            lines.append(f"| {name} | " + " | ".join(
                "-" if c is None else (f"**{c['psnr_db']:.2f}**" if c["psnr_db"] == best else f"{c['psnr_db']:.2f}")
                for c in cells) + " |")
        for key, label, fmt in (("psnr_db", "mean PSNR", "{:.2f}"), ("ssim", "mean SSIM", "{:.3f}"),
                                ("seconds", "mean seconds", "{:.1f}")):
            means = []
            for m in methods:
                found = [runs[f"{n}|{T}|{m}"][key] for n in names if f"{n}|{T}|{m}" in runs]
                means.append(fmt.format(np.mean(found)) if len(found) == len(names) else "-")
            lines.append(f"| {label} | " + " | ".join(means) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--T", default="16,31")
    parser.add_argument("--scenes", default=",".join(SUITE))
    parser.add_argument("--results", type=Path, default=Path("suite_results.json"))
    parser.add_argument("--report", action="store_true", help="only print the table from --results")
    args = parser.parse_args(argv)
    methods, names = args.methods.split(","), args.scenes.split(",")
    Ts = [int(t) for t in args.T.split(",")]
    results = json.loads(args.results.read_text()) if args.results.exists() else {"runs": {}}
    if not args.report:
        for name in names:
            for T in Ts:
                for method in methods:
                    r = {**run_case(name, T, method), "machine": machine_line()}
                    results["runs"][f"{name}|{T}|{method}"] = r
                    tmp = args.results.with_suffix(".tmp")
                    tmp.write_text(json.dumps(results, indent=1))
                    os.replace(tmp, args.results)
                    print(f"{name} T={T} {method}: {r['psnr_db']:.2f} dB / {r['ssim']:.3f}, {r['seconds']:.1f} s",
                          flush=True)
    print(machines(results["runs"]))
    print(table(results["runs"], methods, Ts, names))
    print(validation_report(results["runs"], Ts, names))


if __name__ == "__main__":
    main()
