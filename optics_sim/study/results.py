"""A study folder's results: one part file per finished point, consolidated into Parquet and CSV."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from physics._validate import ParameterError

from .. import io


def part_path(out_dir: str | Path, key: str) -> Path:
    """The part file of point ``key``."""
    return Path(out_dir) / "parts" / f"{key}.json"


def read_parts(out_dir: str | Path) -> dict[str, dict]:
    """Every finished row of a study folder, by key (temporary files of interrupted writes ignored)."""
    out = {}
    for path in sorted((Path(out_dir) / "parts").glob("*.json")):
        if not path.name.startswith("."):
            try:
                row = json.loads(path.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
                row = err
            if not isinstance(row, dict) or row.get("key") != path.stem:
                raise ParameterError("part", path, "a row that optics-sim study wrote (this one is damaged: "
                                     "delete it, and the point runs again)")
            out[path.stem] = row
    return out


def remove_stale_temporaries(out_dir: str | Path) -> list[Path]:
    """Delete temporary files that killed writes left in the study folder and ``parts/`` (never a finished file)."""
    out_dir = Path(out_dir)
    stale = [*out_dir.glob(".*.part*"), *(out_dir / "parts").glob(".*.part*")]
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


ASIDE = "aside"
"""Where a study folder keeps the runs of points no longer in its grid (``aside/parts``,
``aside/points``): out of its table, back in it when an edit brings the points back."""


def set_aside_points_not_in(out_dir: str | Path, keys: set[str]) -> tuple[list[str], list[str]]:
    """Move the part files (and kept outputs) of points no longer in the grid to :data:`ASIDE`,
    and those of grid points found there back (an edited study, then edited back).

    Returns the keys set aside and the keys restored. Nothing is deleted: narrowing an
    axis by mistake costs no finished run.
    """
    out_dir = Path(out_dir)
    aside = out_dir / ASIDE
    restored = []
    for path in sorted((aside / "parts").glob("*.json")) if (aside / "parts").is_dir() else []:
        if path.stem in keys and not part_path(out_dir, path.stem).exists():
            _move(aside / "points" / path.stem, out_dir / "points" / path.stem)
            _move(path, part_path(out_dir, path.stem))
            restored.append(path.stem)
    gone = [key for key in read_parts(out_dir) if key not in keys]
    for key in gone:
        _move(out_dir / "points" / key, aside / "points" / key)
        _move(part_path(out_dir, key), aside / "parts" / f"{key}.json")
    return gone, restored


def _move(source: Path, target: Path) -> None:
    """Move a file or folder that may be missing, replacing an older copy at ``target``."""
    import shutil

    if not source.exists():
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.is_dir():
        shutil.rmtree(target)
    source.replace(target)


def _csv_value(value):
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return "" if value is None else value


_LEADING = ("key", "point", "status", "error", "psnr_db", "ssim")
_GROUPS = ("grid.", "seconds.", "", "metrics.", "versions.")


def _column_rank(name: str) -> tuple:
    """Identity and headline results first, then grid coordinates, timings, configuration, the rest."""
    if name in _LEADING:
        return (0, _LEADING.index(name), name)
    group = next((k for k, g in enumerate(_GROUPS) if g and name.startswith(g)), _GROUPS.index(""))
    return (1 + group, 0, name)


def consolidate(out_dir: str | Path) -> tuple[Path, Path]:
    """Rebuild ``results.parquet`` and ``results.csv`` from the part files (atomically).

    Returns
    -------
    (Path, Path)
        The Parquet and CSV paths. Rows are sorted by grid index, then key.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    out_dir = Path(out_dir)
    rows = sorted(read_parts(out_dir).values(), key=lambda r: (r.get("point", 0), r["key"]))
    columns = sorted(dict.fromkeys(key for row in rows for key in row), key=_column_rank)
    table = pa.Table.from_pylist([{c: row.get(c) for c in columns} for row in rows])
    parquet, csv_path = out_dir / "results.parquet", out_dir / "results.csv"
    with io.atomic_path(parquet) as tmp:
        pq.write_table(table, tmp)
    with io.atomic_path(csv_path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({c: _csv_value(row.get(c)) for c in columns})
    return parquet, csv_path


def load_results(out_dir: str | Path):
    """The results table of a study folder as a ``pyarrow.Table`` (consolidated first)."""
    import pyarrow.parquet as pq

    return pq.read_table(consolidate(out_dir)[0])
