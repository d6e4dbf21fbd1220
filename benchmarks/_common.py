"""Shared pieces of the benchmark scripts: the CACTI videos and the machine line."""

from __future__ import annotations

import os
import platform
from datetime import date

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


def machine_line() -> str:
    """Date, CPU count and processor, for the header of a results table."""
    return (
        f"{date.today().isoformat()}, {os.cpu_count()} CPU cores ({platform.processor() or platform.machine()}), no GPU"
    )
