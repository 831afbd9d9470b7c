"""Non-rigid registration of a source head onto a target head of another topology (then the hair pipeline can run).

``register(source, target)`` (:mod:`.registration`: the pipeline, its report and its own check) aligns the skins
by a similarity (:mod:`.align`), fits them by optimal-step non-rigid ICP (:mod:`.nicp`) and projects the fit onto
the target; landmark files are read by :func:`dresser.io.landmarks.read_landmarks`.
"""

from ..io.landmarks import read_landmarks
from .align import similarity_align
from .nicp import nicp
from .registration import LandmarkError, Registration, register

__all__ = ["register", "Registration", "LandmarkError", "read_landmarks", "similarity_align", "nicp"]
