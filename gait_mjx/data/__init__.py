"""Gait data: motion capture in, reference gait out (see docs/data.md).

io (C3D/TRC/CSV -> MarkerSet) -> marker_map -> filtering -> kinematics -> events -> cycles -> build
(Fourier references, Table 1) -> reference (shared file format and the JAX GaitReference).
Modules are imported explicitly; this package imports nothing (JAX stays out of ``gait-mjx --help``).
"""
