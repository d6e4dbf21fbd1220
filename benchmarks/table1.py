"""The paper's Table 1 on the CACTI benchmark videos, for every reconstruction method.

Rows: NNI, linear, cubic, motion-compensated interpolation, GAP-TV (from cubic and from
the motion-compensated interpolation), INR-paper, INR, INR-physics; columns: random CA vs
SPCA x T = 16, 25, 31; cells: PSNR (dB) / SSIM and wall seconds, averaged over the
selected videos (256 x 256, first T frames). The paper's own figures (its 10 videos,
not public; an RTX 4070 Ti) are printed beside ours and labelled as the paper's.

Runs can be split: every result is merged into ``--results`` (JSON) and the table is
printed from everything gathered there. ``--more-frames`` runs the paper's "more
frames" study instead (T = 32, 64, 128; the CACTI videos have 40-48 frames, so this
uses the procedural scenes) and draws the per-frame PSNR plot.

Examples::

    python benchmarks/table1.py --methods nni,linear,cubic,gaptv
    python benchmarks/table1.py --methods inr --videos drop40 --T 31 --masks spca
    python benchmarks/table1.py --methods inr-paper --budget-s 120
    python benchmarks/table1.py --report
    python benchmarks/table1.py --more-frames --methods nni,cubic,inr --plot more_frames.png
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from _common import load_cacti, machine_line, machines, quiet

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from reconstruct import reconstruct, video_metrics
from scenes import load_scene

METHODS = ["nni", "linear", "cubic", "motion", "gaptv-published", "gaptv", "gaptv-motion", "inr-paper", "inr",
           "inr-physics"]
LABELS = {
    "nni": "NNI",
    "linear": "linear",
    "cubic": "cubic",
    "motion": "motion-comp.",
    "gaptv-published": "GAP-TV as published (8 it.)",
    "gaptv": "GAP-TV",
    "gaptv-motion": "GAP-TV, motion anchor",
    "inr-paper": "INR-paper",
    "inr": "INR",
    "inr-physics": "INR-physics",
}
VIDEOS = ["drop40", "runner40", "traffic48"]
MASKS = ["random", "spca"]
TS = [16, 25, 31]
# Table rows that are a registered method with other options.
VARIANTS = {
    "gaptv-motion": ("gaptv", {"anchor": "motion"}),
    "gaptv-published": ("gaptv", {"solver": "gap", "iterations": 8}),
}
# The paper's Table 1 (its 10 videos): PSNR dB, SSIM by (method, CA, T).
PAPER = {
    ("nni", "random"): [(28.03, 0.85), (26.17, 0.82), (26.19, 0.81)],
    ("nni", "spca"): [(28.83, 0.86), (27.48, 0.84), (25.97, 0.81)],
    ("gaptv-published", "random"): [(28.61, 0.87), (26.68, 0.82), (26.58, 0.81)],
    ("gaptv-published", "spca"): [(29.11, 0.87), (27.81, 0.84), (26.28, 0.81)],
    ("inr-paper", "random"): [(26.44, 0.85), (25.30, 0.79), (25.63, 0.80)],
    ("inr-paper", "spca"): [(26.74, 0.85), (26.25, 0.82), (25.57, 0.78)],
}
PAPER_SECONDS = {"gaptv-published": [79, 142, 162], "inr-paper": [6.2, 6.1, 6.1]}


def run_case(video: np.ndarray, kind: str, method: str, options: dict) -> dict:
    """Simulate the ideal measurement of ``video`` with a ``kind`` mask and reconstruct it."""
    T = video.shape[0]
    operator = StreakOperator(make_mask(MaskConfig(kind, T), video.shape[1:]).mask, T)
    y = operator.forward(video)
    name, fixed = VARIANTS.get(method, (method, {}))
    start = time.perf_counter()
    result = reconstruct(y, operator, name, **fixed, **options)
    seconds = time.perf_counter() - start
    metrics = video_metrics(video, result.video)
    info = {k: v for k, v in result.info.items() if isinstance(v, (int, float))}
    return {
        "psnr_db": metrics["psnr_db"],
        "ssim": metrics["ssim"],
        "psnr_per_frame": metrics["psnr_per_frame"],
        "seconds": seconds,
        "info": info,
        "options": options,
    }


def method_options(method: str, args) -> dict:
    """Options for ``method`` from the command line (the time budgets)."""
    options = quiet(VARIANTS.get(method, (method,))[0])
    if method in ("inr", "inr-physics") and args.budget_s is not None:
        options["time_budget_s"] = args.budget_s
    if method == "inr-paper":
        if args.paper_budget_s is not None:
            options["time_budget_s"] = args.paper_budget_s
        options["batch_size"] = args.paper_batch
    if method in ("gaptv", "gaptv-motion", "gaptv-published") and args.gaptv_budget_s is not None:
        options["time_budget_s"] = args.gaptv_budget_s
    return options


def load_results(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {"runs": {}}


def save_results(path: Path, results: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=1))
    os.replace(tmp, path)


def key(method, kind, T, video) -> str:
    return f"{method}|{kind}|{T}|{video}"


def table(results: dict, videos: list[str]) -> str:
    """Markdown table of the mean PSNR / SSIM and seconds over ``videos``, with the paper's figures."""
    runs = results["runs"]
    cols = [(kind, T) for kind in MASKS for T in TS]
    head = "| method | " + " | ".join(f"{'SPCA' if k == 'spca' else 'random'} T={T}" for k, T in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for method in METHODS:
        cells, any_ours = [], False
        for kind, T in cols:
            found = [runs[key(method, kind, T, v)] for v in videos if key(method, kind, T, v) in runs]
            if len(found) == len(videos):
                any_ours = True
                psnr = np.mean([r["psnr_db"] for r in found])
                ssim = np.mean([r["ssim"] for r in found])
                secs = np.mean([r["seconds"] for r in found])
                cells.append(f"{psnr:.2f} / {ssim:.3f} ({secs:.1f} s)")
            else:
                cells.append("-")
        if any_ours:
            lines.append(f"| {LABELS[method]} (ours) | " + " | ".join(cells) + " |")
        if any((method, k) in PAPER for k in MASKS):
            paper = []
            for kind, T in cols:
                psnr, ssim = PAPER[(method, kind)][TS.index(T)]
                secs = PAPER_SECONDS.get(method)
                paper.append(f"{psnr:.2f} / {ssim:.2f}" + (f" ({secs[TS.index(T)]} s)" if secs else ""))
            lines.append(f"| {LABELS[method]} (paper's, other videos) | " + " | ".join(paper) + " |")
    return "\n".join(lines)


def more_frames(methods: list[str], masks: list[str], frames: list[int], scene_names: list[str], args) -> dict:
    """Per-frame PSNR for T in ``frames`` on procedural scenes: {method|mask|T|scene: result}."""
    out = {}
    for name in scene_names:
        for T in frames:
            video = load_scene(name, size=(256, 256), frames=T)
            for kind in masks:
                for method in methods:
                    r = run_case(video, kind, method, method_options(method, args))
                    out[key(method, kind, T, name)] = r
                    print(f"{name} T={T} {kind} {method}: {r['psnr_db']:.2f} dB {r['seconds']:.1f} s", flush=True)
    return out


def plot_more_frames(runs: dict, path: Path) -> None:
    """Per-frame PSNR curves, one panel per T."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Ts = sorted({int(k.split("|")[2]) for k in runs})
    fig, axes = plt.subplots(1, len(Ts), figsize=(5 * len(Ts), 3.5), squeeze=False)
    for ax, T in zip(axes[0], Ts, strict=True):
        for k, r in runs.items():
            method, kind, t, scene = k.split("|")
            if int(t) == T:
                ax.plot(r["psnr_per_frame"], label=f"{LABELS[method]} {kind} {scene}")
        ax.set(title=f"T = {T}", xlabel="frame", ylabel="PSNR (dB)")
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--videos", default=",".join(VIDEOS))
    parser.add_argument("--T", default=",".join(map(str, TS)))
    parser.add_argument("--masks", default=",".join(MASKS))
    parser.add_argument(
        "--budget-s",
        type=float,
        default=None,
        help="optional training budget of inr and inr-physics (default: none, their iterations)",
    )
    parser.add_argument(
        "--paper-budget-s",
        type=float,
        default=None,
        help="optional training budget of inr-paper (default: none, the published 1500 iterations, on minibatches)",
    )
    parser.add_argument("--paper-batch", type=int, default=8192, help="inr-paper minibatch (the paper: full batch)")
    parser.add_argument("--gaptv-budget-s", type=float, default=None)
    parser.add_argument("--results", type=Path, default=Path("table1_results.json"))
    parser.add_argument("--report", action="store_true", help="only print the table from --results")
    parser.add_argument("--more-frames", action="store_true", help="the T = 32, 64, 128 study instead")
    parser.add_argument("--scenes", default="fan,spinner,lightning", help="scenes of --more-frames")
    parser.add_argument("--plot", type=Path, default=Path("more_frames.png"))
    args = parser.parse_args(argv)
    methods, videos = args.methods.split(","), args.videos.split(",")
    masks, Ts = args.masks.split(","), [int(t) for t in args.T.split(",")]
    results = load_results(args.results)
    if args.more_frames:
        frames = Ts if args.T != ",".join(map(str, TS)) else [32, 64, 128]
        runs = more_frames(methods, masks, frames, args.scenes.split(","), args)
        results.setdefault("more_frames", {}).update(runs)
        save_results(args.results, results)
        plot_more_frames(results["more_frames"], args.plot)
        print(f"plot: {args.plot}")
        return
    if not args.report:
        for video_name in videos:
            for T in Ts:
                video = load_cacti(video_name, T)
                for kind in masks:
                    for method in methods:
                        r = {**run_case(video, kind, method, method_options(method, args)), "machine": machine_line()}
                        results["runs"][key(method, kind, T, video_name)] = r
                        save_results(args.results, results)
                        print(
                            f"{video_name} T={T} {kind} {method}: {r['psnr_db']:.2f} dB / {r['ssim']:.3f}, "
                            f"{r['seconds']:.1f} s",
                            flush=True,
                        )
    print(f"\nMean over {', '.join(VIDEOS)} ({machines(results['runs'])}):\n")
    print(table(results, VIDEOS))


if __name__ == "__main__":
    main()
