"""Energies and solvers on tetrahedral cages: ARAP with vertex constraints and a global scale, the
volumetric Laplacian (harmonic displacement) preview, batched polar decomposition, sparse Cholesky."""

from .arap import ArapSolver
from .polar import polar_rotations

__all__ = ["ArapSolver", "polar_rotations"]
