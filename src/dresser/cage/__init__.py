"""Hull and tetrahedral cage, barycentric embedding."""

from .build_cage import Cage, build_cage
from .embed import barycentric, embed, locate
from .quality import grow_rings, mean_ratio, tet_volumes

__all__ = ["Cage", "build_cage", "embed", "locate", "barycentric", "mean_ratio", "tet_volumes", "grow_rings"]
