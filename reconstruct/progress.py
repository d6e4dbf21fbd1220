"""Run control shared by the iterative methods: the stop rule, progress, threads.

An iterative method loops over :class:`Iterations`, which stops after ``iterations``
steps or once ``time_budget_s`` seconds have passed, whichever comes first, and shows
a tqdm bar when ``progress`` is on and stderr is a terminal. ``time_budget_s=None``
or ``inf`` sets no wall-clock budget; only then does a seeded run repeat bit for bit
whatever the machine's load.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time

import torch
from tqdm import tqdm

from physics._validate import ParameterError, check_int


def check_budget(iterations, time_budget_s) -> tuple[int, float | None]:
    """Validate an iteration count (>= 1) and an optional time budget (seconds, > 0).

    An infinite budget (``inf``, which a TOML configuration can hold) is no budget:
    returned as ``None``.
    """
    iterations = check_int("iterations", iterations, low=1)
    if time_budget_s is None:
        return iterations, None
    if isinstance(time_budget_s, bool) or not isinstance(time_budget_s, (int, float)) or not time_budget_s > 0:
        raise ParameterError("time_budget_s", time_budget_s, "a number of seconds > 0, or inf / None for no budget")
    return iterations, None if math.isinf(time_budget_s) else float(time_budget_s)


def check_progress(progress) -> bool | None:
    """Return ``progress`` if it is True, False or None (a bar only when stderr is a terminal)."""
    if progress is not None and not isinstance(progress, bool):
        raise ParameterError("progress", progress, "true, false or None (a bar only when stderr is a terminal)")
    return progress


class Iterations:
    """Iterate ``0, 1, ...`` until ``iterations`` steps or ``time_budget_s`` seconds are spent.

    Parameters
    ----------
    iterations : int
        Maximum number of steps (>= 1).
    time_budget_s : float or None
        Wall-clock budget in seconds (> 0), checked before each step; ``None``: none.
    progress : bool or None
        Show a tqdm bar; ``None``: only when stderr is a terminal.
    desc : str
        Label of the bar.

    Attributes
    ----------
    count : int
        Steps taken.
    seconds : float
        Wall time from the first step to the end of the last.
    loss : float
        The last value given to :meth:`report`.
    """

    def __init__(
        self, iterations: int, time_budget_s: float | None = None, *, progress: bool | None = None, desc: str = ""
    ):
        self.iterations, self.time_budget_s = check_budget(iterations, time_budget_s)
        self.show = sys.stderr.isatty() if check_progress(progress) is None else progress
        self.desc = desc
        self.count, self.seconds, self.loss = 0, 0.0, float("nan")
        self._bar = None
        self._start = time.perf_counter()

    def __iter__(self):
        self._start = start = time.perf_counter()
        self._bar = tqdm(total=self.iterations, desc=self.desc, disable=not self.show, leave=False)
        try:
            for i in range(self.iterations):
                if self.time_budget_s is not None and time.perf_counter() - start >= self.time_budget_s:
                    break
                self.count = i + 1  # counted when it starts, so a caller's break keeps it
                yield i
                self._bar.update(1)
        finally:
            self.seconds = time.perf_counter() - start
            self._bar.close()

    @property
    def stopped_by(self) -> str:
        """Why the loop ended: ``'iterations'``, ``'time_budget'``, or ``'caller'`` (it broke out itself)."""
        if self.count >= self.iterations:
            return "iterations"
        if self.time_budget_s is not None and self.seconds >= self.time_budget_s:
            return "time_budget"
        return "caller"

    def fraction_done(self, i: int) -> float:
        """Share of the run spent before step ``i``: of the iterations or of the time budget, the larger."""
        done = i / self.iterations
        if self.time_budget_s is not None:
            done = max(done, (time.perf_counter() - self._start) / self.time_budget_s)
        return min(done, 1.0)

    def report(self, loss: float, every: int = 10) -> None:
        """Record the current loss (shown on the bar every ``every`` steps)."""
        self.loss = float(loss)
        if self.show and self.count % every == 0:
            self._bar.set_postfix(loss=f"{self.loss:.3g}")


SEED_MAX = 2**64 - 1
"""The largest seed torch's generators take."""

THREADS_MAX = 1024
"""The most torch CPU threads a method takes (more overflowed torch's own integer)."""


@contextlib.contextmanager
def torch_defaults():
    """Run the block with torch's defaults that the methods compute in (float32 tensors, autograd
    on), whatever the caller set, and restore the caller's after: a float64 default dtype or a
    ``torch.no_grad()`` around the call made the fits fail."""
    dtype = torch.get_default_dtype()
    torch.set_default_dtype(torch.float32)
    try:
        with torch.inference_mode(False), torch.enable_grad():
            yield
    finally:
        torch.set_default_dtype(dtype)


@contextlib.contextmanager
def torch_session(threads: int | None):
    """Run the block with ``threads`` torch CPU threads (``None``: leave as is) and its own random
    state, then restore both: a fit seeds torch's global generator (the weights' initialisation),
    which a caller's own training would otherwise find reseeded.

    A fixed count makes CPU reductions, hence seeded results, reproducible: the same seed
    gives the same video on the same thread count, not across counts.
    """
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(check_int("threads", threads, low=1, high=THREADS_MAX))
    try:
        with torch.random.fork_rng(devices=[]), torch_defaults():
            yield
    finally:
        torch.set_num_threads(before)
