"""Complete benches for tests that use the optics without a run (a run derives these settings)."""

from __future__ import annotations

import dataclasses

from optics_sim.optics.bench import BenchConfig
from optics_sim.optics.dmd import DMDConfig
from optics_sim.optics.galvo import GalvoConfig

STANDALONE = {
    "sensor_pitch_um": 5.5,
    "sensor_rows": 2048,
    "sensor_cols": 2048,
    "roi_rows": 400,
    "roi_cols": 400,
}
SWEEP = {"span_rad": 1.0e-3, "duration_s": 1.6e-3, "start_s": 0.0}


def standalone_bench(*, dmd: DMDConfig | None = None, galvo: GalvoConfig | None = None, **overrides) -> BenchConfig:
    """A bench with every derived setting given: a 256 x 256 DMD region (or ``dmd``'s, sized so
    when it is not), 5.5 um pixels on a 2048 x 2048 chip, a 400 x 400 ROI, a 1 mrad sweep over 1.6 ms from t = 0."""
    dmd = dmd if dmd is not None else DMDConfig()
    if dmd.rows is None or dmd.cols is None:
        dmd = dataclasses.replace(dmd, rows=dmd.rows or 256, cols=dmd.cols or 256)
    galvo = galvo if galvo is not None else GalvoConfig()
    galvo = dataclasses.replace(galvo, **{k: v for k, v in SWEEP.items() if getattr(galvo, k) is None})
    return BenchConfig(dmd=dmd, galvo=galvo, **{**STANDALONE, **overrides})
