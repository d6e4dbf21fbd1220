"""Benchmark data: where the videos are, and fetching them with pinned hashes.

A dataset is named in a scene by ``"<dataset>:<video>"`` (``"cacti:drop40"``). Its files
are looked up, in order, in ``$COSUP_DATA/<dataset>/`` (a local copy: how tests and CI
run) and in the user cache (``$XDG_CACHE_HOME/cosup-toolkit/<dataset>/``, by default
``~/.cache/cosup-toolkit/``), where :func:`fetch` (``optics-sim data fetch cacti``)
downloads them and checks each against its SHA-256.

``cacti``: the grayscale video benchmark of snapshot compressive imaging (256 x 256,
uint8, ``orig`` (H, W, T) in MATLAB v5 files), distributed with the PnP-SCI code of Liu,
Yuan et al. (https://github.com/liuyang12/PnP-SCI_python, folder
``dataset/cacti/grayscale_benchmark``).
"""

from __future__ import annotations

import os
import tempfile
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from physics._validate import ParameterError, check_choice

from .loaders import content_fingerprint

DATA_ENV = "COSUP_DATA"
"""A folder holding ``<dataset>/<file>`` copies; used before the cache."""


@dataclass(frozen=True)
class Dataset:
    """Files of a dataset: video name -> (file name, SHA-256, download address)."""

    description: str
    files: dict[str, tuple[str, str, str]]


_PNP_SCI = "https://raw.githubusercontent.com/liuyang12/PnP-SCI_python/master/dataset/cacti/grayscale_benchmark/"
DATASETS = {
    "cacti": Dataset(
        "grayscale SCI video benchmark, 256 x 256 (PnP-SCI): drop40, runner40, traffic48",
        {
            "drop40": ("drop40.mat", "e0ebedb2d2b908a3e08c84d4246893213a30b4d76544f83cab3e65e3d5de5a7c",
                       _PNP_SCI + "drop40_cacti.mat"),
            "runner40": ("runner40.mat", "188b0151d15d9008e5ebd819af98b6ec09bc319d6ef7bfb0f6e7e322da8e41d4",
                         _PNP_SCI + "runner40_cacti.mat"),
            "traffic48": ("traffic48.mat", "b43d542d3eef97d2bb5d666ff36f5dd60239d35bbcf2b17121c923b019318cf4",
                          _PNP_SCI + "traffic48_cacti.mat"),
        },
    ),
}


def cache_dir() -> Path:
    """The user cache of fetched data: ``$XDG_CACHE_HOME/cosup-toolkit`` or ``~/.cache/cosup-toolkit``."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "cosup-toolkit"


def _folders(dataset: str) -> list[Path]:
    folders = [Path(os.environ[DATA_ENV]) / dataset] if os.environ.get(DATA_ENV) else []
    return [*folders, cache_dir() / dataset]


def is_data_name(name) -> bool:
    """Whether ``name`` names a dataset video (``"<dataset>:<video>"`` with a known dataset)."""
    return isinstance(name, str) and name.partition(":")[0] in DATASETS and ":" in name


def data_path(name: str) -> Path:
    """The local file of ``"<dataset>:<video>"``, else a ParameterError saying how to get it."""
    dataset, _, video = name.partition(":")
    check_choice("dataset", dataset, tuple(DATASETS))
    files = DATASETS[dataset].files
    if video not in files:
        raise ParameterError("scene", name, f"a video of {dataset}: " + ", ".join(f"{dataset}:{v}" for v in files))
    for folder in _folders(dataset):
        if (folder / files[video][0]).is_file():
            return folder / files[video][0]
    looked = ", ".join(str(f) for f in _folders(dataset))
    raise ParameterError("scene", name, f"a fetched video: not found in {looked}; run 'optics-sim data fetch "
                         f"{dataset}' or set {DATA_ENV} to a folder that holds {dataset}/{files[video][0]}")


def pinned_data_path(name: str) -> Path:
    """:func:`data_path`, checked against the pinned SHA-256: a result named ``cacti:drop40`` is
    of that video (another file under its name, in ``$COSUP_DATA``, ran silently as it; 20.9
    against 30.8 dB on a random one). The hash is kept per file, size and change time
    (:func:`~scenes.loaders.content_fingerprint`)."""
    path = data_path(name)
    dataset, _, video = name.partition(":")
    if content_fingerprint(path) != DATASETS[dataset].files[video][1]:
        raise ParameterError("scene", name, f"its pinned file: {path} is another (its SHA-256 differs: truncated "
                             f"or another file); replace it, or delete it and run 'optics-sim data fetch {dataset}'")
    return path


def fetch(dataset: str, *, log=print) -> list[Path]:
    """Download the files of ``dataset`` that are not in the cache yet, checking their SHA-256.

    A download whose hash differs from the pinned one is deleted and reported as an error.
    A file already present with the pinned hash is kept; one in the cache with another
    hash (a truncated copy) is fetched again; one in ``$COSUP_DATA`` with another hash is
    an error naming it (a user's folder is never written).

    Returns
    -------
    list of Path
        The local file of every video of the dataset.
    """
    check_choice("dataset", dataset, tuple(DATASETS))
    out = []
    for video, (file, sha256, url) in DATASETS[dataset].files.items():
        target = cache_dir() / dataset / file
        try:
            present = data_path(f"{dataset}:{video}")
        except ParameterError:
            present = None
        if present is not None:
            if content_fingerprint(present) == sha256:
                out.append(present)
                continue
            if present != target:
                raise ParameterError("dataset", dataset, f"files with the pinned SHA-256: {present} (in "
                                     f"{DATA_ENV}) has another; replace it, or unset {DATA_ENV} to fetch it")
            log(f"{present} has another SHA-256 than the pinned one: fetching it again")
        target.parent.mkdir(parents=True, exist_ok=True)
        log(f"fetching {url}")
        fd, tmp = tempfile.mkstemp(prefix=f".{file}.", suffix=".part", dir=target.parent)
        os.close(fd)
        try:
            try:
                with urllib.request.urlopen(url, timeout=60) as response, open(tmp, "wb") as fh:
                    for block in iter(lambda: response.read(1 << 20), b""):
                        fh.write(block)
            except OSError as err:
                layout = ", ".join(f"{dataset}/{name} (from {source.rsplit('/', 1)[-1]})"
                                   for name, _, source in DATASETS[dataset].files.values())
                raise ParameterError("dataset", dataset, f"a reachable source: {url} failed ({err}); download the "
                                     f"files elsewhere and set {DATA_ENV} to a folder holding {layout}") from None
            found = content_fingerprint(Path(tmp))
            if found != sha256:
                raise ParameterError("dataset", dataset, f"files with the pinned SHA-256: {url} gave {found}, "
                                     f"expected {sha256}")
            os.replace(tmp, target)
        finally:
            Path(tmp).unlink(missing_ok=True)
        out.append(target)
    return out


def verify(dataset: str) -> dict[str, str]:
    """The state of each file of ``dataset``: ``'ok'``, ``'missing'`` or ``'hash differs'`` (with its path)."""
    check_choice("dataset", dataset, tuple(DATASETS))
    states = {}
    for video, (file, sha256, _) in DATASETS[dataset].files.items():
        try:
            path = data_path(f"{dataset}:{video}")
        except ParameterError:
            states[video] = f"missing: no {file} in " + " or ".join(str(f) for f in _folders(dataset))
            continue
        states[video] = f"ok ({path})" if content_fingerprint(path) == sha256 else f"hash differs ({path})"
    return states
