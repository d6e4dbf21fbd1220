"""Shared pieces of the benchmark scripts: the CACTI videos and the machine line."""

from __future__ import annotations

import os
import platform
from datetime import date
from pathlib import Path

import numpy as np

VIDEOS = ("drop40", "runner40", "traffic48")


def load_cacti(name: str, T: int) -> np.ndarray:
    """First ``T`` frames of a CACTI benchmark video as (T, 256, 256) float32 in [0, 1].

    The videos come from ``$COSUP_DATA/cacti`` or the user cache (``optics-sim data fetch cacti``).
    """
    import scenes
    from physics import ParameterError

    try:
        return scenes.load_scene(f"cacti:{name}", frames=T)
    except ParameterError as err:
        raise SystemExit(str(err)) from None


def cpu_model() -> str:
    """The processor's name (Linux ``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_line() -> str:
    """Date, CPU count, processor and its bfloat16 support, for the header of a results table.

    The INRs' speed depends on the last: their default bfloat16 runs only where the CPU
    computes it natively (:func:`reconstruct.inr.fitting.native_bf16`).
    """
    import torch

    from reconstruct.inr.fitting import native_bf16

    bf16 = "native bfloat16" if native_bf16(torch.device("cpu")) else "no native bfloat16"
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{date.today().isoformat()}, {os.cpu_count()} CPU cores ({cpu_model()}, {bf16}), {gpu}"


def machines(runs: dict) -> str:
    """The machine lines of a results file's runs (each cell records its own: a table merged
    from runs of several days or machines names them all), and how many cells each ran."""
    from collections import Counter

    counts = Counter(run.get("machine", "machine not recorded") for run in runs.values())
    return "; ".join(f"{line} ({n} cells)" for line, n in sorted(counts.items()))


def no_options(doc: str) -> None:
    """The command line of a script without options: ``--help`` prints ``doc`` (and runs nothing)."""
    import argparse

    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args()


def quiet(method: str) -> dict:
    """``{"progress": False}`` for a method that takes that option, else no options (the
    interpolations refuse it; :func:`reconstruct.registry.method_options`)."""
    from reconstruct.registry import method_options

    return {"progress": False} if "progress" in method_options(method) else {}


def psnr_damped(video, y, operator, method: str, factor: float, temporal: float | str | None = None) -> float:
    """PSNR of ``method`` with the expansion damped ``factor`` times its automatic choice
    (``operator.misfit_level / 0.25``, which counts the operator's own error as noise) and
    its frame-to-frame changes weighted by ``temporal`` for every method (``'auto'``: as
    the damping; :meth:`physics.ForwardOperator.expand`), or as each method asks (None)."""
    from physics.operator import SCENE_CONTRAST
    from reconstruct import reconstruct, video_metrics

    expand, damp = operator.expand, factor * operator.misfit_level(y) / SCENE_CONTRAST
    forced = {} if temporal is None else {"temporal": temporal}
    operator.expand = lambda measurement, **options: expand(measurement, **{**options, "damp": damp, **forced})
    try:
        return video_metrics(video, reconstruct(y, operator, method, **quiet(method)).video)["psnr_db"]
    finally:
        del operator.expand
