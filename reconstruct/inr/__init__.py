"""Implicit neural representations: the SIREN, its coordinates, the fitting loop, one module per method.

- :mod:`~reconstruct.inr.siren`: the network and the voxel coordinates;
- :mod:`~reconstruct.inr.fitting`: minibatches, the Adam loop, inference, the sample fit;
- :mod:`~reconstruct.inr.coordinates`: motion-compensated coordinates;
- :mod:`~reconstruct.inr.residual`: the network's residual at the samples, interpolated and added back;
- :mod:`~reconstruct.inr.paper` (``'inr-paper'``), :mod:`~reconstruct.inr.space_time`
  (``'inr'``), :mod:`~reconstruct.inr.physics_aware` (``'inr-physics'``).
"""
