"""Garment transfer between bodies of the same topology and pose (Brouet, Sheffer, Boissieux, Cani 2012).

Step 1 (proportional scaling) is here; step 2 (design-preserving optimization) is still to come.
"""

from .reference import reference_bones
from .scaling import ProportionalScaling, bind_garment_scaling

__all__ = ["reference_bones", "bind_garment_scaling", "ProportionalScaling"]
