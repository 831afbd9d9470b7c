"""Garment transfer between bodies of the same topology and pose (Brouet, Sheffer, Boissieux, Cani 2012): bind a
garment to a source body once, apply it to many bodies."""

from .bind import GarmentBinding, bind_garment, transfer_garment
from .reference import reference_bones
from .result import GarmentResult
from .scaling import ProportionalScaling, bind_garment_scaling

__all__ = ["bind_garment", "transfer_garment", "GarmentBinding", "GarmentResult", "bind_garment_scaling",
           "ProportionalScaling", "reference_bones"]
