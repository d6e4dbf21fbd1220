"""Runs: the configuration schema, the pipeline, what a run writes, and the other command-line tasks.

- :mod:`~optics_sim.run.config`: :class:`RunConfig` (saved as ``config.toml``);
- :mod:`~optics_sim.run.pipeline`: :func:`run` (scene -> measurement -> reconstruction
  -> metrics) and :func:`simulate`;
- :mod:`~optics_sim.run.outputs`: the files of a run folder;
- :mod:`~optics_sim.run.commands`: ``mask``, ``optics``, ``render``, ``reconstruct``.
"""

from .config import MODELS, ReconConfig, RunConfig, SceneConfig
from .pipeline import Simulation, load_scene_video, run, simulate

__all__ = ["MODELS", "ReconConfig", "RunConfig", "SceneConfig", "Simulation", "load_scene_video", "run", "simulate"]
