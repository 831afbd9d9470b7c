"""The hair pipeline: bind a groom (strands or cards) to a source head once, apply it to many target heads."""

from .bind import HairBinding, HairResult, bind_hair, retarget_hair

__all__ = ["bind_hair", "retarget_hair", "HairBinding", "HairResult"]
