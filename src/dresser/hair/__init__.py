"""The hair pipeline: bind a groom (strands or cards) to a source head once, apply it to many target heads."""

from .bind import HairBinding, bind_hair, retarget_hair
from .result import HairResult

__all__ = ["bind_hair", "retarget_hair", "HairBinding", "HairResult"]
