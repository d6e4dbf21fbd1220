"""The ``'auto'`` method: choose among methods by their held-out error, then refit the winner on all the data.

Each candidate (a method and its options) reconstructs the video without the
measurement pixels of a seeded tenth of the scene's pixels and is scored by its error
there (:func:`reconstruct.holdout.holdout_error`). The two best may also be blended: the
weight ``w`` of ``w x_1 + (1 - w) x_2`` that predicts the held-out pixels best is found
in closed form (one number fitted to thousands of pixels), and the blend is taken when
it lowers the held-out error by :data:`BLEND_GAIN` or more. The winner (one candidate,
or the blend's two) then reconstructs from every pixel. The cost is the candidates'
costs on the split plus the winner's once more (twice for a blend); the default
candidates (cubic and motion-compensated interpolation, GAP-TV anchored on either, the
space-time INR and the physics-aware INR) take about 15 s plus the INRs' 40 and 46 s on
the split at 256 x 256 x 31 on a 2-core CPU, and the refit.
"""

from __future__ import annotations

import math
import time

import numpy as np

from physics._validate import ParameterError, check_int

from .holdout import score_split, split
from .progress import SEED_MAX, check_budget, check_progress
from .registry import DivergedError, Reconstruction, check_options, method_names, method_options, reconstruct

BLEND_GAIN = 0.01
"""The share by which a blend of the two best candidates must lower the best one's held-out error."""

CANDIDATES = (
    {"method": "cubic"},
    {"method": "motion"},
    {"method": "gaptv"},
    {"method": "gaptv", "options": {"anchor": "motion"}},
    {"method": "inr"},
    {"method": "inr-physics"},
)


def _candidates(entries) -> list[tuple[str, dict]]:
    if not isinstance(entries, (list, tuple)):
        raise ParameterError("candidates", entries, 'a list of method names or {method, options} tables, '
                                                    'e.g. ["cubic", "gaptv"]')
    out = []
    for k, entry in enumerate(entries):
        if isinstance(entry, str):
            entry = {"method": entry}
        if not isinstance(entry, dict) or "method" not in entry or set(entry) - {"method", "options"}:
            raise ParameterError(f"candidates[{k}]", entry, "a method name or a table {method, options}")
        if entry["method"] == "auto":
            raise ParameterError(f"candidates[{k}]", entry, "a method other than 'auto'")
        if entry["method"] not in method_names():
            raise ParameterError(f"candidates[{k}]", entry["method"],
                                 f"one of the registered methods ({', '.join(sorted(set(method_names()) - {'auto'}))})")
        options = entry.get("options", {})
        if not isinstance(options, dict):
            raise ParameterError(f"candidates[{k}].options", options, "a table of the method's options")
        check_options(entry["method"], options, prefix=f"candidates[{k}].options")
        out.append((entry["method"], dict(options)))
    if not out:
        raise ParameterError("candidates", entries, "at least one method")
    return out


def _with_common(method: str, options: dict, seed: int, progress: bool | None) -> dict:
    """A candidate's options with auto's ``seed`` (and ``progress``) where it takes one and does not set it."""
    takes = method_options(method)
    common = {"seed": seed, **({"progress": progress} if progress is not None else {})}
    return {**{k: v for k, v in common.items() if k in takes}, **options}


def auto(y, operator, *, candidates=None, holdout: float = 0.1, seed: int = 0, blend: bool = True,
         time_budget_s: float | None = None, progress: bool | None = None) -> Reconstruction:
    """Reconstruct with the candidate (or blend of two) of the smallest held-out error (module docstring).

    Parameters
    ----------
    y : (rows, cols) array
        Measurement.
    operator : physics.ForwardOperator
    candidates : list of str or {method, options} tables, optional
        What to choose among; default :data:`CANDIDATES`.
    holdout : float
        Share of the scene's pixels held out for the choice, in (0, 0.5].
    seed : int
        Seed of the held-out pixels, and of every candidate that takes a seed and does not
        set its own.
    blend : bool
        Consider the blend of the two best candidates.
    time_budget_s : float or None
        Wall-clock seconds (> 0) for scoring the candidates, which are scored in their
        listed order (the default's cheapest first) until it is spent; the first is always
        scored, and the refit is outside it. The choice then depends on the machine's load
        (``info["skipped"]`` lists what was left out). None or ``inf``: every candidate.
    progress : bool or None
        The candidates' progress bars (None: each method's default, a bar when stderr is
        a terminal).

    Returns
    -------
    Reconstruction
        The winner's video; ``info``: ``choice`` (``method``, ``options``; for a blend
        ``method`` is ``'blend'`` and ``members`` lists the two with their ``weight``),
        ``holdout`` (per candidate: ``method``, ``options``, ``holdout_rmse``,
        ``seconds``; a candidate whose fit diverged: ``holdout_rmse`` inf and its
        ``error``), ``skipped`` (the candidates the time budget left unscored),
        ``holdout_rmse`` (the winner's), ``selection_seconds``, ``refit``
        (the winner's own ``info`` on all the data; a list of two for a blend),
        ``seconds``.
    """
    start = time.perf_counter()
    check_progress(progress)
    seed = check_int("seed", seed, low=0, high=SEED_MAX)  # the seeded candidates': refused before any runs
    y = operator.check_measurement(y)
    pool = _candidates(CANDIDATES if candidates is None else candidates)
    _, budget = check_budget(1, time_budget_s)
    pixels = split(operator, holdout, seed)
    scores, predictions, skipped, diverged = [], [], [], []
    for k, (method, options) in enumerate(pool):
        if budget is not None and scores and time.perf_counter() - start >= budget:
            skipped = [{"method": m, "options": o} for m, o in pool[k:]]
            break
        tic = time.perf_counter()
        try:
            score = score_split(y, operator, method, pixels, **_with_common(method, options, seed, progress))
        except DivergedError as err:  # a candidate that diverges loses; the others still compete
            diverged.append(err)
            score = {"holdout_rmse": math.inf, "seconds": time.perf_counter() - tic, "prediction": None,
                     "error": str(err)}
        predictions.append(score.pop("prediction"))
        scores.append({"method": method, "options": options, **score})
    if len(diverged) == len(scores):
        raise diverged[0]
    order = np.argsort([s["holdout_rmse"] for s in scores], kind="stable")
    members = [(scores[order[0]], 1.0)]
    rmse = scores[order[0]]["holdout_rmse"]
    if blend and len(scores) > 1 and predictions[order[1]] is not None:
        target = y[pixels[1]]
        weight, mixed = _blend_weight(predictions[order[0]], predictions[order[1]], target)
        if mixed < (1 - BLEND_GAIN) * rmse:
            members, rmse = [(scores[order[0]], weight), (scores[order[1]], 1.0 - weight)], mixed
    selection_seconds = time.perf_counter() - start
    refits = [reconstruct(y, operator, member["method"], **_with_common(member["method"], member["options"], seed,
                                                                        progress)) for member, _ in members]
    if len(members) == 1:
        video, choice, refit_info = refits[0].video, {"method": members[0][0]["method"],
                                                      "options": members[0][0]["options"]}, refits[0].info
    else:
        video = sum(np.float32(w) * r.video.astype(np.float32) for (_, w), r in zip(members, refits, strict=True))
        choice = {"method": "blend", "options": {},
                  "members": [{"method": m["method"], "options": m["options"], "weight": w} for m, w in members]}
        refit_info = [r.info for r in refits]
    info = {
        "choice": choice,
        "holdout": scores,
        "skipped": skipped,
        "holdout_rmse": rmse,
        "selection_seconds": selection_seconds,
        "refit": refit_info,
        "seconds": time.perf_counter() - start,
    }
    return Reconstruction(video, info)


def _blend_weight(first: np.ndarray, second: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """The weight ``w`` in [0, 1] of ``w first + (1 - w) second`` nearest ``target`` (least squares), and its RMS."""
    first, second, target = (np.asarray(a, np.float64) for a in (first, second, target))
    d = first - second
    denom = float(d @ d)
    w = float(np.clip((target - second) @ d / denom, 0.0, 1.0)) if denom > 0 else 1.0
    return w, float(np.sqrt(np.mean((w * first + (1 - w) * second - target) ** 2)))
