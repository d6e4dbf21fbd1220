"""Motion-compensated interpolation: moving content carries its samples across frames.

With an SPCA every frame is sampled at the same ~1/T of the pixels, so per-frame
interpolation cannot use the other frames at all. Content that moves does carry
information across frames: a sample taken at pixel ``p`` in frame ``s`` of content
moving at ``v`` pixels per frame shows the same content at ``p + v (t - s)`` in frame
``t``. Here ``v`` is estimated per block of pixels and frame by block matching the
samples of each frame against a dense estimate of its neighbouring frames, and each
frame is then interpolated (normalised convolution) from its own samples plus the
samples of the ``reach`` frames on either side moved along that motion. Static content
of constant brightness (``v = 0``) gains nothing and loses nothing; a brightness change
is taken for motion and averaged across frames (docs/reconstruction.md), which the held-out
error of ``auto`` sees.

Velocities are in pixels per frame, ``(rows, columns)``.
"""

from .compensation import compensated_frames, iterated_motion, motion_compensated_interpolation
from .matching import candidate_velocities, estimate_motion
from .method import motion
from .trajectories import dense_velocity, trajectories

__all__ = [
    "candidate_velocities",
    "compensated_frames",
    "dense_velocity",
    "estimate_motion",
    "iterated_motion",
    "motion",
    "motion_compensated_interpolation",
    "trajectories",
]
