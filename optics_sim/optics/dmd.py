"""The DMD in the object plane: mirror pitch, row spacing, square or diamond layout, fill factor, tilt.

The DMD surface is the plane z = 0 of the DMD frame (docs/architecture.md).
Pixel (m, n) of an M x N pattern has its centre at
``x = (n - (N - 1) / 2) * pitch``, ``y = ((M - 1) / 2 - m) * row_pitch``; in the
diamond layout odd rows are displaced by half a pitch along +x. ``pitch_um`` is the
centre spacing along a row; rows are ``row_spacing`` pitches apart (1 unless set). The
DLP4500 (:data:`DMD_PRESETS`) addresses its 7.6 um mirrors, turned by 45 degrees, on
rows 5.4 um apart with a 10.8 um pitch along a row (7.6 * sqrt 2 = 10.8): its native
diamond array. Its square-pixel mode (``dlp4500-square``, layout ``paired``) addresses a
square grid of 10.8 um pixels, each the two mirrors of two neighbouring native rows:
pattern pixel ``(m, n)`` drives native mirrors ``(2m, n)`` and ``(2m + 1, n)``
(:meth:`DMDConfig.native`, :meth:`DMDConfig.to_native`); the pixel's centre is its two
mirrors' centroid, a quarter pitch right of the even mirror. The default region (rows a
whole pitch apart, the odd ones shifted by half a pitch) is a diamond lattice of 10.8 um
cells, not the DLP4500's addressing.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from physics._validate import ParameterError, check_array, check_choice, check_int, check_positive, check_range

from ..config import require_derived


@dataclass(frozen=True)
class DMDConfig:
    """Geometry of the DMD pattern region.

    Parameters
    ----------
    pitch_um : float
        Pixel centre spacing along a row (um, in [1, 100]).
    layout : {'diamond', 'square', 'paired'}
        The DLP4500's diamond grid (odd rows shifted by half a pitch), a square grid, or
        a square grid of pixels that are each two mirrors of a native diamond array with
        rows half a pitch apart (the DLP4500's square-pixel mode; :meth:`native`).
    fill_factor : float
        Reflecting fraction of a pixel's area, in (0, 1] (of a paired pixel: its two
        mirrors' area over pitch^2, the native array's fill).
    tilt_deg : float
        Micromirror tilt of the "on" state (degrees).
    row_spacing : float
        Centre spacing between rows, in pitches (1: rows a pitch apart). The DLP4500's native
        diamond array has 0.5 (rows 5.4 um apart). Only the diamond layout takes another
        value, from 0.5 to 1; a ratio, so that a sweep of the pitch keeps the lattice.
    rows, cols : int or None
        Size of the pattern region in pixels (M, N). None: the scene's size, set by the
        bench setup (:func:`optics_sim.bench.setup.effective_setup`).
    window_transmission : float
        Transmission of the DMD's cover window, in (0, 1].
    bit_depth : int
        How grey levels of the displayed frames (scene x code) are shown. 0: as analogue
        reflectance, the semantics of a real scene imaged onto a binary code (the COSUP
        camera in use). 1: binary frames, the scene halftoned by Floyd-Steinberg error
        diffusion and then multiplied by the code (the paper's animations at 10 kHz).
        2-8: pulse-width modulation, ``bit_depth`` binary bit-planes per frame, plane
        ``k`` (most significant first) shown for ``2^k / (2^bit_depth - 1)`` of the
        frame period, so the sweep moves on between planes (see :func:`display_frames`).
    """

    pitch_um: float = 10.8
    layout: Literal["square", "diamond", "paired"] = "diamond"
    fill_factor: float = 0.92
    tilt_deg: float = 12.0
    rows: int | None = None
    cols: int | None = None
    window_transmission: float = 0.96
    bit_depth: int = 0
    row_spacing: float = 1.0

    def __post_init__(self):
        # A DMD's mirrors are 5.4-13.7 um apart; 0.0108 is a pitch typed in mm.
        check_range("dmd.pitch_um", self.pitch_um, 1.0, 100.0)
        check_choice("dmd.layout", self.layout, ("square", "diamond", "paired"))
        if self.layout != "diamond" and self.row_spacing != 1.0:
            raise ParameterError("dmd.row_spacing", self.row_spacing, f"1 for the {self.layout} layout (square pixels)")
        check_range("dmd.row_spacing", self.row_spacing, 0.5, 1.0)
        check_range("dmd.fill_factor", self.fill_factor, 1e-6, 1.0)
        check_range("dmd.tilt_deg", self.tilt_deg, -45.0, 45.0)
        for name in ("rows", "cols"):
            if getattr(self, name) is not None:
                check_int(f"dmd.{name}", getattr(self, name), low=1)
        check_range("dmd.window_transmission", self.window_transmission, 1e-6, 1.0)
        check_int("dmd.bit_depth", self.bit_depth, low=0, high=8)

    @property
    def pitch_mm(self) -> float:
        """Pixel centre spacing (mm)."""
        return self.pitch_um * 1e-3

    @property
    def row_pitch_mm(self) -> float:
        """Centre spacing between rows (mm)."""
        return self.pitch_um * self.row_spacing * 1e-3

    @property
    def rows_per_period(self) -> int:
        """Rows in one period of the lattice down the columns: 1, or 2 (an even and an odd
        row) where odd rows are shifted (diamond; paired, whose native mirrors are)."""
        return 1 if self.layout == "square" else 2

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the pattern region, which must be set (or derived from the scene)."""
        return (require_derived("dmd.rows", self.rows, "scene.rows"),
                require_derived("dmd.cols", self.cols, "scene.cols"))

    @property
    def half_extent_mm(self) -> tuple[float, float]:
        """Half width and half height (x, y) of the pattern region (mm), pixel edges included."""
        if self.layout == "paired":
            return self.native().half_extent_mm
        rows, cols = self.shape
        shift = 0.5 if self.layout == "diamond" and rows > 1 else 0.0
        return (0.5 * (cols + shift) * self.pitch_mm, 0.5 * rows * self.row_pitch_mm)

    def native(self) -> DMDConfig:
        """The mirror array itself: this DMD, or for the paired layout the diamond array of
        twice the rows, half a pitch apart, whose mirror pairs are its pixels."""
        if self.layout != "paired":
            return self
        rows = None if self.rows is None else 2 * self.rows
        return dataclasses.replace(self, layout="diamond", row_spacing=0.5, rows=rows)

    def to_native(self, pattern: np.ndarray) -> np.ndarray:
        """A pattern (..., rows, cols) as the native mirrors show it (:meth:`native`): each
        row twice for the paired layout, else itself."""
        return np.repeat(pattern, 2, axis=-2) if self.layout == "paired" else pattern

    def pixel_centres_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres of all pattern pixels in the DMD frame.

        Returns
        -------
        x, y : (rows, cols) ndarray
            Centre coordinates in mm.
        """
        rows, cols = self.shape
        m, n = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        x = (n - (cols - 1) / 2) * self.pitch_mm
        if self.layout == "diamond":
            x = x + 0.5 * self.pitch_mm * (m % 2)
        elif self.layout == "paired":
            x = x + 0.25 * self.pitch_mm
        y = ((rows - 1) / 2 - m) * self.row_pitch_mm
        return x, y

    def lattice_vectors_mm(self) -> np.ndarray:
        """The primitive vectors ``a1, a2`` of the centres' lattice (rows of a (2, 2) array, mm,
        x right, y up): of the mirrors, or for the paired layout of its square pixels."""
        shift = 0.5 * self.pitch_mm if self.layout == "diamond" else 0.0
        return np.array([[self.pitch_mm, 0.0], [shift, -self.row_pitch_mm]])

    def neighbour_offsets_mm(self) -> np.ndarray:
        """Centre offsets (8, 2) of the mirrors whose cells border a mirror's cell, mm.

        ``+-a1, +-a2, +-(a1 + a2), +-(a1 - a2)`` of :meth:`lattice_vectors_mm`. Where a
        mirror's outline reaches nearer to one of these centres than to its own (the
        diamond outlines of rows a whole pitch apart do), that part is the neighbour's:
        every model of the array clips the outlines so (the sensor-grid footprint, the
        light tracer's start points, the grating's mirror polygon).
        """
        a1, a2 = self.lattice_vectors_mm()
        return np.array([sign * step for step in (a1, a2, a1 + a2, a1 - a2) for sign in (1, -1)])

    def check_pattern(self, pattern) -> np.ndarray:
        """A pattern for this DMD: an ``(rows, cols)`` array in [0, 1], else a ParameterError."""
        pattern = check_array("pattern", pattern, ndim=2)
        if pattern.shape != self.shape:
            raise ParameterError("pattern", pattern, f"shape {self.shape} (bench.dmd rows, cols)")
        if pattern.size and (pattern.min() < 0 or pattern.max() > 1):
            raise ParameterError("pattern", pattern, "values in [0, 1]")
        return pattern

    def mirror_outline_mm(self) -> np.ndarray:
        """Corners of one mirror around its centre, in mm, counter-clockwise.

        The mirror's area is ``fill_factor`` times the pixel cell (pitch x row pitch);
        square layout: axis-aligned square; diamond: the square rotated by 45 degrees. Where
        diamonds of that area overlap their neighbours (rows more than half a pitch apart),
        the outline is enlarged until the part nearer its own centre than to a neighbour's,
        which every model of the array keeps (:meth:`neighbour_offsets_mm`), has that area:
        unenlarged, the default lattice's mirrors reflected 0.845 of a cell for a fill
        factor of 0.92.

        Returns
        -------
        (4, 2) ndarray
        """
        if self.layout == "paired":
            raise ParameterError("dmd.layout", self.layout, "a mirror array: use DMDConfig.native() for its mirrors")
        half = 0.5 * math.sqrt(self.pitch_mm * self.row_pitch_mm * self.fill_factor)
        square = np.array([[half, half], [-half, half], [-half, -half], [half, -half]])
        if self.layout == "square":
            return square
        diamond = np.array([[half * math.sqrt(2), 0.0], [0.0, half * math.sqrt(2)],
                            [-half * math.sqrt(2), 0.0], [0.0, -half * math.sqrt(2)]])
        return diamond * _diamond_scale(self.pitch_mm, self.row_pitch_mm, self.fill_factor)


def clip_polygon(polygon: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The part of a convex polygon (K, 2) where ``r . normal <= offset`` (Sutherland-Hodgman, one plane)."""
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        da, db = a @ normal - offset, b @ normal - offset
        if da <= 0:
            out.append(a)
        if da * db < 0:
            out.append(a + (b - a) * da / (da - db))
    return np.array(out)


def polygon_area(polygon: np.ndarray) -> float:
    """Area of a counter-clockwise polygon (K, 2) (the shoelace formula)."""
    e = np.roll(polygon, -1, axis=0) - polygon
    return 0.5 * float(np.sum(polygon[:, 0] * e[:, 1] - polygon[:, 1] * e[:, 0]))


def clip_to_cell(polygon: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """The part of ``polygon`` nearer its centre (the origin) than to each of ``neighbours`` (N, 2)."""
    for c in neighbours:
        polygon = clip_polygon(polygon, c, 0.5 * c @ c)
    return polygon


@functools.lru_cache(maxsize=64)
def _diamond_scale(pitch_mm: float, row_pitch_mm: float, fill: float) -> float:
    """Factor on a diamond of ``fill`` x the cell's area whose part within its cell has that area."""
    lattice = DMDConfig(pitch_um=pitch_mm * 1e3, layout="diamond", row_spacing=row_pitch_mm / pitch_mm,
                        fill_factor=fill, rows=1, cols=1)
    neighbours = lattice.neighbour_offsets_mm()
    r = math.sqrt(0.5 * pitch_mm * row_pitch_mm * fill)  # the diamond's half-diagonal
    diamond = np.array([[r, 0.0], [0.0, r], [-r, 0.0], [0.0, -r]])
    target = fill * pitch_mm * row_pitch_mm * (1 - 1e-12)

    def area(scale: float) -> float:
        return polygon_area(clip_to_cell(diamond * scale, neighbours))

    if area(1.0) >= target:
        return 1.0
    low, high = 1.0, 2.0
    while area(high) < target and high < 64.0:  # a large enough diamond covers the whole cell
        low, high = high, 2.0 * high
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if area(mid) < target else (low, mid)
    return high


# TI DLP4500 (the paper's AJD-4500): 912 x 1140 mirrors of 7.6 um pitch on a 45-degree grid.
# Mirror gap 0.6 um (assumed: the datasheet gives the pitch only): 7.0 um mirrors, fill 0.840.
_DLP4500 = {"pitch_um": 10.8, "fill_factor": round((7.6 - 0.6) ** 2 / (10.8 * 5.4), 4), "tilt_deg": 12.0}

DMD_PRESETS = {
    # Addressed natively: rows 5.4 um apart, odd rows shifted by 5.4 um.
    "dlp4500": {**_DLP4500, "row_spacing": 0.5, "layout": "diamond"},
    # Its square-pixel mode: 10.8 um pixels of two mirrors each (570 x 912 on the whole array).
    "dlp4500-square": {**_DLP4500, "layout": "paired"},
    # TI DLP7000: 13.68 um square mirrors, 12 degrees; the same assumed 0.6 um gap.
    "dlp7000": {"pitch_um": 13.68, "layout": "square", "fill_factor": round((13.68 - 0.6) ** 2 / 13.68**2, 4),
                "tilt_deg": 12.0},
}
"""Named DMDs: the :class:`DMDConfig` fields each sets (the others keep their defaults)."""


def dmd_preset(name: str, **fields) -> DMDConfig:
    """The :class:`DMDConfig` of a named DMD (:data:`DMD_PRESETS`), with ``fields`` set on top."""
    check_choice("dmd preset", name, tuple(DMD_PRESETS))
    return DMDConfig(**{**DMD_PRESETS[name], **fields})


def footprint_samples(dmd: DMDConfig, per_pitch: int = 6) -> np.ndarray:
    """Points of one mirror's reflecting area, as (row, col) offsets in pixel units.

    A regular ``per_pitch`` x ``per_pitch`` grid per pitch is kept where it lies inside
    :meth:`DMDConfig.mirror_outline_mm` and nearer to this mirror's centre than to a
    neighbour's (the diamond outlines reach past their cell). Each point stands for an
    equal share of the mirror's light; used by the sensor-grid forward model.

    A paired pixel's points are its two native mirrors' (half as many rows of each per
    pitch), about their centroid.

    Returns
    -------
    (K, 2) ndarray
        Offsets (row, col); rows grow downwards (-y), columns along +x.
    """
    if dmd.layout == "paired":
        # Native row units are half a pixel; the even mirror sits a quarter pixel up and left
        # of the pair's centroid, the odd one a quarter down and right.
        mirror = footprint_samples(dmd.native(), per_pitch) * (0.5, 1.0)
        return np.concatenate([mirror - 0.25, mirror + 0.25])
    per_pitch = int(per_pitch)
    grid = (np.arange(-per_pitch, per_pitch) + 0.5) / per_pitch
    dy, dx = np.meshgrid(-grid, grid, indexing="ij")
    points = np.stack([dx.ravel() * dmd.pitch_mm, dy.ravel() * dmd.row_pitch_mm], axis=1)
    outline = dmd.mirror_outline_mm()
    inside = np.ones(len(points), bool)
    for a, b in zip(outline, np.roll(outline, -1, axis=0), strict=True):
        edge = b - a
        inside &= edge[0] * (points[:, 1] - a[1]) - edge[1] * (points[:, 0] - a[0]) >= 0
    neighbours = dmd.neighbour_offsets_mm()
    own = np.linalg.norm(points, axis=1)
    nearest = np.min(np.linalg.norm(points[:, None] - neighbours[None], axis=-1), axis=1)
    keep = inside & (own <= nearest)
    return np.stack([-points[keep, 1] / dmd.row_pitch_mm, points[keep, 0] / dmd.pitch_mm], axis=1)


def halftone(frames: np.ndarray) -> np.ndarray:
    """Floyd-Steinberg error diffusion of frames ``(F, M, N)`` in [0, 1] to binary, all frames at once.

    Raster order, weights 7/16 (right), 3/16, 5/16, 1/16 (next row, left to centre to
    right), threshold 0.5; on a diamond DMD the rows are taken as stored (the
    half-pixel shift of odd rows is ignored). Returns float32 0/1 of the same shape.
    """
    work = np.array(frames, dtype=np.float64)
    _, rows, cols = work.shape
    out = np.zeros_like(work, dtype=np.float32)
    for i in range(rows):
        row, below = work[:, i], work[:, i + 1] if i + 1 < rows else None
        for j in range(cols):
            value = row[:, j]
            on = value >= 0.5
            out[:, i, j] = on
            error = value - on
            if j + 1 < cols:
                row[:, j + 1] += error * (7 / 16)
            if below is not None:
                if j > 0:
                    below[:, j - 1] += error * (3 / 16)
                below[:, j] += error * (5 / 16)
                if j + 1 < cols:
                    below[:, j + 1] += error * (1 / 16)
    return out


class BitPlaneDisplay:
    """Frames shown by pulse-width modulation: per frame, binary bit-planes in time slots.

    Parameters
    ----------
    frames : (F, M, N) ndarray
        Frames in [0, 1], quantised to ``2^bits - 1`` levels.
    bits : int
        Bit-planes per frame (2 to 8).
    frame_period_s : float
        Duration of a frame; frame ``f`` is shown during ``[f, f + 1] * frame_period_s``.

    Notes
    -----
    Calling it with ``(frame, t_start_s, t_end_s)`` gives the pattern that a step
    integrates: each plane weighted by the fraction of the step it is shown in. Within
    a step the planes' order is not resolved (a step moves the image by at most
    ``exposure.max_step_px``).
    """

    def __init__(self, frames: np.ndarray, bits: int, frame_period_s: float):
        self.bits = check_int("bits", bits, low=2, high=8)
        self.frame_period_s = check_positive("frame_period_s", frame_period_s)
        levels = np.rint(np.clip(frames, 0.0, 1.0) * (2**bits - 1)).astype(np.uint16)
        self.frames = (levels / (2**bits - 1)).astype(np.float32)
        """The frames as quantised, (F, M, N): what a whole frame period shows on average."""
        # Most significant plane first; plane k lasts 2^k of 2^bits - 1 time units.
        order = np.arange(bits - 1, -1, -1)
        self.planes = ((levels[:, None] >> order[None, :, None, None]) & 1).astype(np.float32)
        durations = 2.0 ** order / (2**bits - 1)
        self.edges = np.concatenate([[0.0], np.cumsum(durations)])

    def __call__(self, frame: int, t_start_s: float, t_end_s: float) -> np.ndarray:
        start = t_start_s / self.frame_period_s - frame
        end = t_end_s / self.frame_period_s - frame
        if end <= start:  # an instant: the plane shown then
            k = int(np.clip(np.searchsorted(self.edges, start, side="right") - 1, 0, self.bits - 1))
            return self.planes[frame, k]
        overlap = np.clip(np.minimum(self.edges[1:], end) - np.maximum(self.edges[:-1], start), 0.0, None)
        return np.tensordot(overlap / (end - start), self.planes[frame], axes=1).astype(np.float32)


def display_frames(video: np.ndarray, mask: np.ndarray, dmd: DMDConfig, frame_period_s: float):
    """What the DMD shows of a video ``(F, M, N)`` through the code ``mask`` ``(M, N)``, by ``dmd.bit_depth``.

    Returns
    -------
    patterns : (F, M, N) float32 ndarray
        The frames as shown (analogue, halftoned, or the quantised product for PWM).
    shown : callable or None
        For PWM a :class:`BitPlaneDisplay` (``(frame, t_start_s, t_end_s) -> pattern``
        of a step); None when a frame's pattern is the same all through its period.
    """
    video = np.asarray(video, dtype=np.float32)
    if dmd.bit_depth == 0:
        return video * mask[None], None
    if dmd.bit_depth == 1:
        return halftone(video) * mask[None], None
    display = BitPlaneDisplay(video * mask[None], dmd.bit_depth, frame_period_s)
    return display.frames, display
