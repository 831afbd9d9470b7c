"""Garment transfer between bodies of the same topology and pose (Brouet, Sheffer, Boissieux, Cani 2012)."""

from .reference import reference_bones
from .scaling import ProportionalScaling, bind_garment_scaling
from .transfer import GarmentBinding, GarmentResult, bind_garment, read_tight

__all__ = ["bind_garment", "GarmentBinding", "GarmentResult", "bind_garment_scaling", "ProportionalScaling",
           "reference_bones", "read_tight"]
