"""``optics-sim``: the command line (also ``python -m optics_sim``).

Thin: parses arguments into configuration objects and calls :mod:`optics_sim.pipeline`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._validate import ParameterError, parse_size
from .coded_aperture import KINDS, LATTICES, MaskConfig
from .config import load_toml, replace_dotted


def _parse_options(pairs: list[str]) -> dict:
    import tomllib

    options = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ParameterError("--option", pair, "expected KEY=VALUE, e.g. time_budget_s=20")
        try:
            options[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            options[key] = value
    return options


def _add_recon_args(p: argparse.ArgumentParser) -> None:
    import reconstruct

    p.add_argument(
        "--method", default="nni", choices=sorted(reconstruct.METHODS), help="reconstruction method (default: nni)"
    )
    p.add_argument(
        "--option", action="append", metavar="KEY=VALUE", help="method option, repeatable (e.g. time_budget_s=20)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="optics-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("mask", help="build a coded aperture and its coverage map")
    p.add_argument("--T", type=int, default=16, help="number of frames (default 16)")
    p.add_argument("--size", default="256x256", help="DMD region as ROWSxCOLS (default 256x256)")
    p.add_argument("--lattice", default="square", choices=LATTICES)
    p.add_argument("--kind", default="spca", choices=KINDS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, type=Path)

    p = sub.add_parser("run", help="scene -> measurement -> reconstruction, with metrics and figures")
    p.add_argument("--config", type=Path, help="a config.toml (e.g. from an earlier run); flags override it")
    p.add_argument("--scene", help="procedural scene name or video path (default: fan)")
    p.add_argument("--T", type=int, help="number of frames (default 31)")
    p.add_argument("--size", help="DMD region as ROWSxCOLS (default 256x256)")
    p.add_argument("--ca", choices=KINDS, help="coded aperture (default spca)")
    p.add_argument("--lattice", choices=LATTICES)
    p.add_argument("--model", choices=("ideal",), help="forward model (default ideal)")
    p.add_argument("--noise-sigma", type=float, help="Gaussian noise std in scene full-scale units")
    p.add_argument("--photons", type=float, help="photons per unit sample for Poisson noise (0: off)")
    p.add_argument("--seed", type=int, help="noise and mask seed")
    p.add_argument(
        "--set", action="append", metavar="DOTTED=VALUE", help="set any configuration value, e.g. --set scene.start=4"
    )
    _add_recon_args(p)
    p.add_argument("--out", type=Path, default=Path("out/run"), help="output folder (default out/run)")

    p = sub.add_parser("reconstruct", help="reconstruct a saved measurement")
    p.add_argument("measurement", type=Path, help="measurement .exr/.npy/.png")
    p.add_argument("--mask", required=True, type=Path, help="mask .npy or .png")
    p.add_argument("--T", type=int, help="number of frames (default: from the shapes)")
    p.add_argument("--truth", type=Path, help="ground-truth video to score against")
    _add_recon_args(p)
    p.add_argument("--out", required=True, type=Path)
    return parser


def _run_config(args):
    from .pipeline import ReconConfig, RunConfig

    config = load_toml(RunConfig, args.config) if args.config else RunConfig()
    updates = {
        "scene.name": args.scene,
        "mask.T": args.T,
        "mask.kind": args.ca,
        "mask.lattice": args.lattice,
        "model": args.model,
        "noise.sigma": args.noise_sigma,
        "noise.photons": args.photons,
        "seed": args.seed,
        "mask.seed": args.seed,
    }
    if args.size:
        rows, cols = parse_size("--size", args.size)
        updates.update({"scene.rows": rows, "scene.cols": cols})
    for key, value in updates.items():
        if value is not None:
            config = replace_dotted(config, key, value)
    for pair in args.set or []:
        key, value = next(iter(_parse_options([pair]).items()))
        config = replace_dotted(config, key, value)
    options = {**config.recon.options, **_parse_options(args.option)}
    return replace_dotted(config, "recon", ReconConfig(args.method, options))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from . import pipeline

        if args.command == "mask":
            rows, cols = parse_size("--size", args.size)
            info = pipeline.mask_command(MaskConfig(args.kind, args.T, args.lattice, args.seed), (rows, cols), args.out)
            print(
                f"mask {args.kind} T={args.T}: alpha={info['alpha']} beta={info['beta']} "
                f"min_sq_distance={info['min_sq_distance']} density={info['density']:.3f} "
                f"transmittance={info['transmittance']:.4f} -> {args.out}"
            )
        elif args.command == "run":
            pipeline.run(_run_config(args), args.out)
        elif args.command == "reconstruct":
            from .pipeline import ReconConfig

            pipeline.reconstruct_command(
                args.measurement,
                args.mask,
                args.out,
                T=args.T,
                truth=args.truth,
                recon=ReconConfig(args.method, _parse_options(args.option)),
            )
    except ParameterError as err:
        print(f"optics-sim {args.command}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
