"""The configuration of one run: scene, coded aperture, forward model, reconstruction, and the bench.

A :class:`RunConfig` is everything a run depends on. It is saved as ``config.toml``
with the run's outputs, and the saved file reruns the run exactly
(``optics-sim run --config out/config.toml``). Settings that follow from others are not
stored (see :mod:`optics_sim.bench.setup` for the bench's derived settings).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from physics._validate import ParameterError, check_choice, check_int, check_range
from physics.noise import NoiseConfig
from reconstruct.metrics import SSIM_MIN_SIDE

from ..bench.setup import BenchSetup, CameraConfig, field_psf_for
from ..coded_aperture import MAX_SIDE, MaskConfig
from ..config import get_dotted
from ..exposure import ExposureConfig
from ..optics.bench import BenchConfig
from ..render.config import RenderConfig
from ..sensor import SensorConfig

MODELS = ("ideal", "bench")


@dataclass(frozen=True)
class SceneConfig:
    """The dynamic scene: a procedural scene name (see ``scenes.list_scenes()``) or a video path.

    Attributes
    ----------
    name : str
    rows, cols : int
        Size of the DMD pattern region in DMD pixels (at least 11, the window of the
        SSIM the run reports).
    start : int
        First frame taken from a video file (procedural scenes ignore it).
    seed : int
        Seed of a procedural scene.
    options : dict
        A procedural scene's own options (:func:`scenes.scene_options`), e.g. for
        ``photo`` ``{image = "astronaut", motion = "rotate", speed = 1.0}``, for ``fan``
        ``{blades = 5}``; checked against its generator's keyword parameters. A video's:
        ``white_level`` (the stored value that maps to 1, e.g. 4095 for 12-bit data in
        16-bit files) and ``variable`` (the array of a ``.mat`` file)
        (:data:`scenes.VIDEO_OPTIONS`).
    """

    name: str = "fan"
    rows: int = 256
    cols: int = 256
    start: int = 0
    seed: int = 0
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        import scenes

        check_int("scene.rows", self.rows, low=SSIM_MIN_SIDE, high=MAX_SIDE)
        check_int("scene.cols", self.cols, low=SSIM_MIN_SIDE, high=MAX_SIDE)
        check_int("scene.start", self.start, low=0)
        check_int("scene.seed", self.seed, low=0)
        if not isinstance(self.name, str) or not self.name.strip():
            raise ParameterError("scene.name", self.name, "a scene name or a video path")
        if self.name in scenes.SCENES:
            scenes.check_scene_options(self.name, self.options, prefix="scene.options")
        else:
            scenes.check_video_options(self.name, self.options, prefix="scene.options")

    def with_absolute_files(self, base=None) -> SceneConfig:
        """This scene with the files it reads absolute (:func:`scenes.absolute_files`: a relative
        path from ``base`` where it is there, else from the working folder), so that a saved
        configuration reruns from any folder."""
        import scenes

        name, options = scenes.absolute_files(self.name, dict(self.options), base)
        return self if (name, options) == (self.name, self.options) else dataclasses.replace(self, name=name,
                                                                                            options=options)


@dataclass(frozen=True)
class ReconConfig:
    """Reconstruction method and its options (keyword arguments of the method).

    Both are checked on construction: the method against :func:`reconstruct.method_names`,
    the options against the method's keyword-only parameters.

    Attributes
    ----------
    method : str
    options : dict
    holdout : float
        > 0: also reconstruct without this share of the scene's pixels (the measurement
        pixels they light) and report the error there (``metrics.json``: ``holdout_rmse``,
        :func:`reconstruct.holdout.holdout_error`), an estimate of the error that needs no
        ground truth; at most 0.5. 0: no hold-out run.
    """

    method: str = "nni"
    options: dict = field(default_factory=dict)
    holdout: float = 0.0

    def __post_init__(self):
        import reconstruct

        check_choice("recon.method", self.method, reconstruct.method_names())
        reconstruct.check_options(self.method, self.options, prefix="recon.options")
        check_range("recon.holdout", self.holdout, 0.0, 0.5)


#: The sections each model does not use: set away from their defaults they are refused, so
#: that a run or a study's axis cannot record a setting that changes nothing.
IGNORED_BY = {"bench": ("noise",), "ideal": ("bench", "render", "exposure", "sensor", "camera")}


def _first_change(config, default, prefix: str):
    """The first ``(dotted name, value)`` where the dataclass ``config`` differs from ``default``, or None."""
    for f in dataclasses.fields(config):
        value, base = getattr(config, f.name), getattr(default, f.name)
        if dataclasses.is_dataclass(value) and dataclasses.is_dataclass(base) and type(value) is type(base):
            changed = _first_change(value, base, f"{prefix}.{f.name}")
            if changed is not None:
                return changed
        elif value != base:
            return f"{prefix}.{f.name}", value
    return None


@dataclass(frozen=True)
class RunConfig:
    """Everything one run depends on; saved as ``config.toml`` with its outputs.

    Attributes
    ----------
    scene : SceneConfig
    mask : MaskConfig
        The coded aperture; ``mask.T`` is the number of frames.
    model : {'bench', 'ideal'}
        Forward model: ``bench`` renders the physical bench (Mitsuba: LED, DMD, real
        relay lenses, galvo sweep) and takes a raw frame with the sensor model, then
        calibrates; ``ideal`` is the discrete eq. 1 model.
    noise : NoiseConfig
        Ideal-model noise (the bench's noise is the sensor's).
    recon : ReconConfig
    seed : int
        Seed of the measurement noise.
    bench, render, exposure, sensor, camera
        The bench model's optics, rendering, timing, camera sensor and shot settings
        (:class:`~optics_sim.bench.setup.BenchSetup`; the settings it derives from the
        scene, T and the sensor are left unset here).
    """

    scene: SceneConfig = field(default_factory=SceneConfig)
    mask: MaskConfig = field(default_factory=MaskConfig)
    model: Literal["bench", "ideal"] = "bench"
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    recon: ReconConfig = field(default_factory=ReconConfig)
    seed: int = 0
    bench: BenchConfig = field(default_factory=BenchConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    exposure: ExposureConfig = field(default_factory=ExposureConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)

    def __post_init__(self):
        check_choice("model", self.model, MODELS)
        check_int("seed", self.seed, low=0)
        for section in IGNORED_BY[self.model]:
            changed = _first_change(getattr(self, section), type(getattr(self, section))(), section)
            if changed is not None:
                other = "ideal" if self.model == "bench" else "bench"
                default = get_dotted(type(self)(model=self.model), changed[0])
                raise ParameterError(changed[0], changed[1], f"only its default ({default!r}): a setting of the "
                                     f"{other} model, which model = {self.model!r} does not use (it would change "
                                     "nothing)")

    def unused_settings(self) -> dict[str, str]:
        """The settings this configuration leaves unused, by dotted name, each with why.

        A study refuses an axis over one of them (it would run the same point again and
        again); a single run takes them, since an axis over another setting may make them
        count (``bench.galvo.sine_duty`` with an axis over ``bench.galvo.drive``).
        """
        import scenes

        unused = {}
        if self.mask.kind == "spca":
            unused["mask.seed"] = "the SPCA is not drawn from a seed (mask.kind = 'random' or 'bernoulli' is)"
        if self.scene.name in scenes.SCENES:
            unused["scene.start"] = f"the procedural scene {self.scene.name!r} has no frames to skip"
        else:
            unused["scene.seed"] = f"the video {self.scene.name!r} is not drawn from a seed"
        if self.model == "ideal":
            if self.noise.sigma == 0 and self.noise.photons == 0 and self.recon.holdout == 0:
                unused["seed"] = "the ideal model without noise draws nothing from it (noise.sigma = noise.photons = 0)"
            return unused
        galvo = self.bench.galvo
        if galvo.drive == "linear":
            unused["bench.galvo.sine_duty"] = ("the linear drive has no sine (only bench.galvo.drive = 'sinusoidal' "
                                               "uses it)")
        if galvo.jitter_rad == 0:
            for name in ("jitter_seed", "jitter_max_hz", "jitter_repeats"):
                unused[f"bench.galvo.{name}"] = "the galvo has no jitter (bench.galvo.jitter_rad = 0)"
        forward = self.render.engine != "mitsuba"
        for name in (("spp", "sampler", "max_depth") if forward else ("rays_per_mirror",)):
            unused[f"render.{name}"] = (f"the {self.render.engine!r} engine does not use it"
                                        + (" (render.engine = 'mitsuba' does)" if forward else ""))
        if self.camera.render_noise == "add" or not forward:
            unused["camera.max_render_passes"] = ("one render pass is taken (camera.render_noise = 'match' with a "
                                                  "forward engine takes more)")
        return unused

    @property
    def bench_setup(self) -> BenchSetup:
        """The bench-side settings as a :class:`~optics_sim.bench.setup.BenchSetup`, with
        ``camera.field_psf`` as the run's method asks where it is not set."""
        camera = dataclasses.replace(self.camera, field_psf=field_psf_for(self.camera.field_psf, self.recon.method))
        return BenchSetup(self.bench, self.render, self.exposure, self.sensor, camera)
