"""Shared pieces of the benchmark scripts: the shared videos and the machine line."""

from __future__ import annotations

import os
import platform
from datetime import date
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cacti"
VIDEOS = ("drop40", "runner40", "traffic48")


def load_cacti(name: str, T: int) -> np.ndarray:
    """First ``T`` frames of a shared benchmark video as (T, 256, 256) float32 in [0, 1]."""
    import scenes

    path = DATA / f"{name}.mat"
    if not path.is_file():
        raise SystemExit(f"shared video {path} not found (expected ../shared/data/cacti beside the repository)")
    return scenes.load_video(path, frames=T)


def machine_line() -> str:
    """Date, CPU count and processor, for the header of a results table."""
    return (
        f"{date.today().isoformat()}, {os.cpu_count()} CPU cores ({platform.processor() or platform.machine()}), no GPU"
    )
