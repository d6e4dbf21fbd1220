"""Declarative sensitivity studies: a TOML file -> a grid of runs -> a resumable results table.

- :mod:`~optics_sim.study.spec`: the study file, parsed and validated, and its grid of points;
- :mod:`~optics_sim.study.rows`: one results row per point (configuration, metrics, host, versions);
- :mod:`~optics_sim.study.results`: part files and the consolidated Parquet / CSV table;
- :mod:`~optics_sim.study.executors`: in-process, local process pool, Ray;
- :mod:`~optics_sim.study.runner`: :func:`run_study` (resumable);
- :mod:`~optics_sim.study.plots`: the figures of a study folder.
"""

from .executors import default_workers
from .results import consolidate, load_results, read_parts
from .runner import run_study
from .spec import Axis, PlotSpec, Point, Study, load_study, parse_study, range_values

__all__ = [
    "Axis",
    "PlotSpec",
    "Point",
    "Study",
    "consolidate",
    "default_workers",
    "load_results",
    "load_study",
    "parse_study",
    "range_values",
    "read_parts",
    "run_study",
]
