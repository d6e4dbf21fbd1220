"""``optics-sim``: the command line (also ``python -m optics_sim``).

Thin: parses arguments into configuration objects and calls :mod:`optics_sim.run`
and :mod:`optics_sim.study`. Building the parser imports neither torch nor the
renderer, so ``--help`` and bad flags answer at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from physics._validate import ParameterError, parse_size

from .coded_aperture import KINDS, LATTICES, MaskConfig
from .config import load_toml, replace_dotted
from .optics.dmd import DMD_PRESETS, dmd_preset
from .sensor.model import SENSOR_PRESETS, sensor_preset

LATTICE_HELP = ("the pixel lattice the SPCA measures its distances on (eq. 3): square (default) or diamond (odd rows "
                "shifted half a pixel, as the DLP4500's); set apart from bench.dmd.layout, and for T = 16 and 31 "
                "both give the same code")

FLAGS = {"out_dir": "--out", "export_lab": "--export-lab", "workers": "--workers", "distortion": "--distortion"}
"""Python parameter names that the command line sets by a flag, as its messages name them."""
POSITIONAL = {"plot": {"out_dir": "DIR"}}
"""Per command, Python parameter names that it sets by a positional argument instead."""


def _parse_options(pairs: list[str], flag: str = "--option") -> dict:
    import tomllib

    options = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            example = "time_budget_s=20" if flag == "--option" else "bench.defocus_um=50"
            raise ParameterError(flag, pair, f"expected KEY=VALUE, e.g. {example}")
        try:
            options[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            options[key] = value
    return options


def _add_recon_args(p: argparse.ArgumentParser, default: str | None) -> None:
    import reconstruct  # its registry only: the methods (and torch) load when one runs

    p.add_argument(
        "--method",
        default=default,
        choices=reconstruct.method_names(),
        help=f"reconstruction method (default: {default or 'the configuration’s, else nni'})",
    )
    p.add_argument(
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="method option, repeatable (e.g. iterations=20); time budgets take inf for none",
    )


def _add_out(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder whole")


def _add_presets(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", choices=tuple(SENSOR_PRESETS),
                   help="sensor preset (default cmv4000-mono; cmv4000-colour: the paper's Bayer camera)")
    p.add_argument("--dmd", choices=tuple(DMD_PRESETS),
                   help="DMD preset (default: a 10.8 um diamond lattice; dlp4500: the native DLP4500 array; "
                        "dlp4500-square: its square-pixel mode, mirror pairs as 10.8 um pixels)")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other failure of the command line."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(prog="optics-sim", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an internal error")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    mask = MaskConfig()  # a run's defaults: one coded aperture by default
    p = sub.add_parser("mask", help="build a coded aperture and its coverage map")
    p.add_argument("--T", type=int, default=mask.T, help=f"number of frames (default {mask.T})")
    p.add_argument("--size", help="DMD region as ROWSxCOLS (default: a run's scene size, scene.rows x scene.cols)")
    p.add_argument("--lattice", default=mask.lattice, choices=LATTICES,
                   help=LATTICE_HELP)
    p.add_argument("--kind", default=mask.kind, choices=KINDS, help=f"coded aperture (default {mask.kind})")
    p.add_argument("--seed", type=int, default=mask.seed, help=f"seed of the random kinds (default {mask.seed})")
    _add_out(p)

    p = sub.add_parser("run", help="scene -> measurement -> reconstruction, with metrics and figures")
    p.add_argument("--config", type=Path, help="a config.toml (e.g. from an earlier run); flags override it")
    p.add_argument("--scene", help="procedural scene (fan, spinner, photo, ...), dataset video (cacti:drop40) or "
                   "video path: .npy, .mat, multi-page .tif, a folder of frames, .gif/.mp4 (default: fan; "
                   "optics-sim data list)")
    p.add_argument("--T", type=int, help="number of frames (default 31)")
    p.add_argument("--size", help="DMD region as ROWSxCOLS (default 256x256)")
    p.add_argument("--ca", choices=KINDS, help="coded aperture (default spca)")
    p.add_argument("--lattice", choices=LATTICES,
                   help=LATTICE_HELP)
    p.add_argument("--model", choices=("bench", "ideal"), help="forward model (default bench)")
    _add_presets(p)
    p.add_argument("--quality", choices=("draft", "default", "high"), help="bench render quality (default default)")
    p.add_argument("--noise-sigma", type=float, help="Gaussian noise std in scene full-scale units")
    p.add_argument("--photons", type=float, help="photons per unit sample for Poisson noise (0: off)")
    p.add_argument("--seed", type=int, help="seed of the run's draws: its noise (seed), mask (mask.seed) and, on "
                   "the bench, render (render.seed)")
    p.add_argument(
        "--set",
        action="append",
        metavar="DOTTED=VALUE",
        help="set any configuration value (applied after the other flags), e.g. --set scene.start=4, "
        "--set recon.options.iterations=20",
    )
    _add_recon_args(p, None)
    p.add_argument("--out", type=Path, default=Path("out/run"), help="output folder (default out/run)")
    p.add_argument("--export-lab", type=Path, metavar="DIR",
                   help="also write the bench shot as a lab's files (raw frames, patterns, lab.toml) into DIR")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder whole")

    p = sub.add_parser("optics", help="lens report: EFL/BFL, magnification, spots, distortion, PSFs")
    p.add_argument("--config", type=Path,
                   help="a config.toml whose [bench], [render] (the LED, the mirrors) and scene size to analyse")
    p.add_argument("--size", help="DMD region as ROWSxCOLS")
    _add_presets(p)
    p.add_argument("--set", action="append", metavar="DOTTED=VALUE",
                   help="set any configuration value, e.g. --set bench.defocus_um=20")
    _add_out(p)

    p = sub.add_parser("render", help="render the bench's per-time-step sensor images (EXR), no sensor noise")
    p.add_argument("--config", type=Path, help="a config.toml; flags override it")
    p.add_argument("--scene", help="procedural scene name or video path")
    p.add_argument("--T", type=int, help="number of frames")
    p.add_argument("--size", help="DMD region as ROWSxCOLS")
    p.add_argument("--ca", choices=KINDS, help="coded aperture")
    p.add_argument("--quality", choices=("draft", "default", "high"))
    _add_presets(p)
    p.add_argument("--set", action="append", metavar="DOTTED=VALUE")
    _add_out(p)

    p = sub.add_parser("study", help="run (or resume) a sensitivity study from a TOML file")
    p.add_argument("file", type=Path, help="study file (see docs/studies.md)")
    p.add_argument("--out", required=True, type=Path, help="study folder; an existing one is resumed")
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run on Ray: no value for a local Ray, 'auto' or an address for a cluster",
    )
    p.add_argument("--workers", type=int, help="local worker processes (default: the cores)")
    p.add_argument("--retry-failed", action="store_true", help="run failed points again")

    p = sub.add_parser("plot", help="draw a study folder's figures (PNG and PDF)")
    p.add_argument("dir", type=Path, help="study folder written by 'optics-sim study'")

    p = sub.add_parser("data", help="benchmark videos: fetch them (pinned SHA-256) or list where they are")
    p.add_argument("action", choices=("fetch", "list"), help="fetch into the user cache, or list the files")
    p.add_argument("dataset", nargs="?", default="cacti", help="dataset (default cacti)")

    p = sub.add_parser("calibrate", help="calibrate a bench from a lab folder's files (see docs/lab.md)")
    p.add_argument("lab", type=Path, help="lab folder with a lab.toml (e.g. written by run --export-lab)")
    p.add_argument("--distortion", default="auto",
                   help="distortion model: none, radial, poly3, poly4, poly5 or auto (default: the one that "
                        "predicts held-out dots best)")
    _add_out(p)

    p = sub.add_parser("reconstruct", help="reconstruct a run's saved measurement or, with a lab's --calibration, "
                                          "a raw frame")
    p.add_argument("measurement", type=Path,
                   help="measurement .exr/.npy/.png (a run's), or a lab's raw frame with its --calibration")
    p.add_argument("--mask", type=Path,
                   help="mask .npy or .png (with --calibration, default: the one lab.toml records for the frame)")
    p.add_argument("--T", type=int, help="number of frames (default: from the shapes)")
    p.add_argument("--truth", type=Path,
                   help="ground-truth video (a file, or a dataset video such as cacti:drop40) to score against, "
                   "or a run's config.toml (its scene)")
    p.add_argument("--calibration", type=Path,
                   help="a lab calibration.npz (optics-sim calibrate), the measurement a raw camera frame; or a "
                        "bench run's own calibration.npz, the measurement that run's")
    p.add_argument("--dark", type=Path, nargs="+", help="dark frames to subtract instead of the calibration's")
    p.add_argument("--field-psf", action=argparse.BooleanOptionalAction, default=None,
                   help="with --calibration: blur with the calibrated blur across the field (its measured "
                        "kernels), or (--no-field-psf) with its median Gaussian; default: as the method asks "
                        "(the kernels for gaptv)")
    _add_recon_args(p, "nni")
    _add_out(p)
    for command in sub.choices.values():  # after the command too; unset there, the top level's value stands
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show the traceback of an internal error")
    return parser


def _run_config(args):
    """The run configuration: ``--config`` (or the defaults), then the flags, then ``--set``."""
    import scenes

    from .run.config import ReconConfig, RunConfig

    config = load_toml(RunConfig, args.config) if args.config else RunConfig()
    if args.config:  # a video or image path saved relative to the configuration's folder, or to where it ran
        config = dataclasses.replace(config, scene=config.scene.with_absolute_files(args.config.parent))
    model = getattr(args, "model", None) or config.model
    for flag in ("camera", "dmd"):
        if getattr(args, flag, None) and model != "bench":
            # the ideal model has neither: the run would record a camera or DMD it never used
            raise ParameterError(f"--{flag}", getattr(args, flag), f"only with --model bench (the run's model is "
                                 f"{model!r})")
    scene = getattr(args, "scene", None)
    scene = None if scene is None else scenes.absolute_scene(scene)  # as saved, to compare with the config's
    if scene is not None and scene != config.scene.name:
        # Another scene starts from its own defaults: the saved options belong to the saved scene.
        config = replace_dotted(config, "scene", dataclasses.replace(config.scene, name=scene, options={}))
    updates = {
        "mask.T": getattr(args, "T", None),
        "mask.kind": getattr(args, "ca", None),
        "mask.lattice": getattr(args, "lattice", None),
        "model": getattr(args, "model", None),
        "camera.quality": getattr(args, "quality", None),
        "noise.sigma": getattr(args, "noise_sigma", None),
        "noise.photons": getattr(args, "photons", None),
        "seed": getattr(args, "seed", None),
        "mask.seed": getattr(args, "seed", None),
    }
    if args.size:
        rows, cols = parse_size("--size", args.size)
        updates.update({"scene.rows": rows, "scene.cols": cols})
    if getattr(args, "camera", None):
        config = dataclasses.replace(config, sensor=sensor_preset(args.camera))
    if getattr(args, "dmd", None):
        config = dataclasses.replace(config, bench=dataclasses.replace(config.bench, dmd=dmd_preset(args.dmd)))
    for key, value in updates.items():
        if value is not None:
            config = replace_dotted(config, key, value)
    if getattr(args, "seed", None) is not None and config.model == "bench":
        # the render's Monte-Carlo noise is most of a bench shot's: a seed that kept it understated the spread
        config = replace_dotted(config, "render.seed", args.seed)
    method = getattr(args, "method", None)
    options = _parse_options(getattr(args, "option", None))
    if method is not None or options:
        # Another method starts from its own defaults: the saved options belong to the saved method.
        same = method is None or method == config.recon.method
        base = config.recon.options if same else {}
        config = replace_dotted(config, "recon", ReconConfig(method or config.recon.method, {**base, **options}))
    for pair in args.set or []:
        key, value = next(iter(_parse_options([pair], "--set").items()))
        config = replace_dotted(config, key, value)
    # files named by --scene or --set: saved to rerun from anywhere
    return dataclasses.replace(config, scene=config.scene.with_absolute_files())


def _mask(args) -> None:
    from .run.commands import mask_command
    from .run.config import SceneConfig

    scene = SceneConfig()
    rows, cols = parse_size("--size", args.size) if args.size is not None else (scene.rows, scene.cols)
    config = MaskConfig(args.kind, args.T, args.lattice, args.seed)
    info = mask_command(config, (rows, cols), args.out, overwrite=args.overwrite)
    shown = ("alpha", "beta", "permuted_alpha", "permuted_beta", "min_sq_distance", "density", "transmittance")
    figures = " ".join(f"{k}={info[k]:.4g}" if isinstance(info[k], float) else f"{k}={info[k]}"
                       for k in shown if k in info)
    print(f"mask {args.kind} T={args.T}: {figures} -> {args.out}")


def _run(args) -> None:
    from .run.pipeline import run

    run(_run_config(args), args.out, overwrite=args.overwrite, export_lab=args.export_lab)


def _optics(args) -> None:
    from .run.commands import optics_command

    summary = optics_command(_run_config(args), args.out, overwrite=args.overwrite)
    print(
        f"relay-1 magnification {summary['relay1_magnification']:.4f}, galvo shear "
        f"{summary['galvo_shear_mm_per_rad']:.2f} mm/rad -> {args.out}"
    )


def _render(args) -> None:
    from .run.commands import render_command

    render_command(_run_config(args), args.out, overwrite=args.overwrite)


def _study(args) -> int:
    from .study import run_study

    summary = run_study(
        args.file,
        args.out,
        executor="ray" if args.ray else "local",
        ray_address=None if args.ray in (None, "local") else args.ray,
        workers=args.workers,
        retry_failed=args.retry_failed,
    )
    moves = (("shared", "repeats given their run's row (their seeds change nothing)"),
             ("set_aside", "no longer in the grid set aside in aside/"), ("restored", "restored from aside/"))
    moved = "".join(f", {summary[k]} {what}" for k, what in moves if summary[k])
    print(
        f"{summary['ok']} ok, {summary['failed']} failed of {summary['points']} points "
        f"({summary['skipped']} already done{moved}) -> {summary['results']}"
    )
    if summary["other_code"]:
        print(f"{summary['other_code']} of the points already done were computed by other code than this "
              "(their rows' versions.code differs): delete their parts/ files to run them again")
    return 3 if summary["failed"] else 0


def _plot(args) -> None:
    from .study.plots import plot_study

    for path in plot_study(args.dir):
        print(path)


def _reconstruct(args) -> None:
    from .run.commands import reconstruct_command
    from .run.config import ReconConfig

    reconstruct_command(
        args.measurement,
        args.mask,
        args.out,
        T=args.T,
        truth=args.truth,
        calibration=args.calibration,
        dark=args.dark,
        field_psf=args.field_psf,
        recon=ReconConfig(args.method, _parse_options(args.option)),
        overwrite=args.overwrite,
    )


def _calibrate(args) -> None:
    from .run.commands import calibrate_command

    calibrate_command(args.lab, args.out, distortion=args.distortion, overwrite=args.overwrite)


def _data(args) -> None:
    from scenes import data

    if args.action == "fetch":
        for path in data.fetch(args.dataset):
            print(path)
    else:
        for video, state in data.verify(args.dataset).items():
            print(f"{args.dataset}:{video}  {state}")


COMMANDS = {"calibrate": _calibrate, "data": _data, "mask": _mask, "run": _run, "optics": _optics,
            "render": _render, "study": _study, "plot": _plot, "reconstruct": _reconstruct}


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _interrupted(err: BaseException) -> bool:
    """Whether ``err`` is, or was raised from, a KeyboardInterrupt (Dr.Jit re-raises one
    inside a kernel's Python callback as a RuntimeError)."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM (timeout, a scheduler) as Ctrl-C: outputs cleaned up, a study's table written


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code: 0, 2 for a bad input (one line on stderr), 1 for an
    internal error (one line; ``--debug`` shows the traceback), 3 for a study that finished with failed
    points, 130 when interrupted (SIGINT or SIGTERM)."""
    import signal
    import threading

    args = build_parser().parse_args(argv)
    prefix = f"optics-sim {args.command}"
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return COMMANDS[args.command](args) or 0
    except ParameterError as err:
        names = {**FLAGS, **POSITIONAL.get(args.command, {})}
        if err.name in names:  # the Python name of a setting the command line gives as a flag
            err = ParameterError(names[err.name], err.value, err.allowed)
        print(f"{prefix}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:
        where = f" ({err.filename})" if err.filename else ""
        print(f"{prefix}: error: {_one_line(err.strerror or err)}{where}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Exception) as err:  # noqa: BLE001  (one line for the user; --debug for the traceback)
        if _interrupted(err):
            print(f"{prefix}: interrupted", file=sys.stderr)
            return 130
        if args.debug:
            raise
        print(f"{prefix}: internal error: {type(err).__name__}: {_one_line(err)} (rerun with --debug for the "
              "traceback)", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
