"""The ``'auto'`` method: choose among methods by their held-out error, then refit the winner on all the data.

Each candidate (a method and its options) reconstructs the video from all but a seeded
tenth of the measurement's lit pixels and is scored by its error on that tenth
(:func:`reconstruct.holdout.holdout_error`); the one with the smallest error then
reconstructs from every pixel. The cost is the candidates' costs on the split plus the
winner's once more; the default candidates (cubic and motion-compensated interpolation,
GAP-TV anchored on either, the space-time INR) take about 15 s plus the INR's 40 s on the
split at 256 x 256 x 31 on a 2-core CPU, and the refit.
"""

from __future__ import annotations

import time

from physics._validate import ParameterError

from .holdout import holdout_error
from .registry import Reconstruction, check_options, reconstruct

CANDIDATES = (
    {"method": "cubic"},
    {"method": "motion"},
    {"method": "gaptv"},
    {"method": "gaptv", "options": {"anchor": "motion"}},
    {"method": "inr"},
)


def _candidates(entries) -> list[tuple[str, dict]]:
    out = []
    for k, entry in enumerate(entries):
        if isinstance(entry, str):
            entry = {"method": entry}
        if not isinstance(entry, dict) or "method" not in entry or set(entry) - {"method", "options"}:
            raise ParameterError(f"candidates[{k}]", entry, "a method name or a table {method, options}")
        if entry["method"] == "auto":
            raise ParameterError(f"candidates[{k}]", entry, "a method other than 'auto'")
        options = dict(entry.get("options", {}))
        check_options(entry["method"], options, prefix=f"candidates[{k}].options")
        out.append((entry["method"], options))
    if not out:
        raise ParameterError("candidates", entries, "at least one method")
    return out


def auto(y, operator, *, candidates=None, holdout: float = 0.1, seed: int = 0) -> Reconstruction:
    """Reconstruct with the candidate of the smallest held-out error (module docstring).

    Parameters
    ----------
    y : (rows, cols) array
        Measurement.
    operator : physics.ForwardOperator
    candidates : list of str or {method, options} tables, optional
        What to choose among; default :data:`CANDIDATES`.
    holdout : float
        Share of the lit pixels held out for the choice, in (0, 0.5].
    seed : int
        Seed of the held-out pixels.

    Returns
    -------
    Reconstruction
        The winner's video; ``info``: ``choice`` (``method``, ``options``), ``holdout`` (per
        candidate: ``method``, ``options``, ``holdout_rmse``, ``seconds``),
        ``holdout_rmse`` (the winner's), ``selection_seconds``, ``refit`` (the winner's
        own ``info`` on all the data), ``seconds``.
    """
    start = time.perf_counter()
    y = operator.check_measurement(y)
    pool = _candidates(CANDIDATES if candidates is None else candidates)
    scores = []
    for method, options in pool:
        score = holdout_error(y, operator, method, fraction=holdout, seed=seed, **options)
        scores.append({"method": method, "options": options, **score})
    selection_seconds = time.perf_counter() - start
    best = min(scores, key=lambda s: s["holdout_rmse"])
    refit = reconstruct(y, operator, best["method"], **best["options"])
    info = {
        "choice": {"method": best["method"], "options": best["options"]},
        "holdout": scores,
        "holdout_rmse": best["holdout_rmse"],
        "selection_seconds": selection_seconds,
        "refit": refit.info,
        "seconds": time.perf_counter() - start,
    }
    return Reconstruction(refit.video, info)
