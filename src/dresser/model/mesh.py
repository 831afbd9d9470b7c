"""Polygon mesh with everything a studio file carries alongside the positions."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import ValidationError
from ._frozen import FrozenDict, freeze_arrays, freeze_meta, readonly

#: The per-face categorical sets an OBJ file carries (``g``, ``o``, ``usemtl``, ``s``).
FACE_SET_KINDS = ("group", "object", "material", "smoothing")


@dataclass(frozen=True, eq=False)
class FaceSet:
    """A per-face label such as the OBJ group.

    Parameters
    ----------
    names : tuple of str
        The distinct labels, in order of first appearance.
    index : (m,) int64
        For every face, the position of its label in ``names``, or -1 where the face has none.
    """

    names: tuple
    index: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        idx = readonly(self.index, np.int64, 1, "FaceSet.index")
        if idx.size and (idx.min() < -1 or idx.max() >= len(self.names)):
            raise ValidationError(
                f"face set index must lie in [-1, {len(self.names) - 1}], got [{idx.min()}, {idx.max()}]"
            )
        object.__setattr__(self, "index", idx)

    def mask(self, name):
        """Boolean (m,) mask of faces whose label is ``name`` or, for OBJ ``g a b``, contains it as a word."""
        hits = [i for i, n in enumerate(self.names) if n == name or name in n.split()]
        return np.isin(self.index, hits)


@dataclass(frozen=True, eq=False)
class Mesh:
    """A polygon mesh.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions, in file order.
    face_vertices : (c,) int64
        Vertex index of every face corner, faces one after another, in file order.
    face_sizes : (m,) int64
        Number of corners of every face (>= 3). The original polygons are kept for writing back;
        :attr:`F` is their triangulation for computation.
    uv : (t, 2) float64, optional
        Texture coordinates. Indexed per corner by ``face_uv`` when given, else one per vertex (t == n).
    face_uv : (c,) int64, optional
        Index into ``uv`` for every corner (OBJ ``f v/vt``), -1 where a corner has none.
    normals : (q, 3) float64, optional
        Normals, indexed per corner by ``face_normals`` when given, else one per vertex.
    face_normals : (c,) int64, optional
        Index into ``normals`` for every corner (OBJ ``f v//vn``), -1 where a corner has none.
    face_sets : mapping str -> FaceSet
        Per-face labels; keys from :data:`FACE_SET_KINDS` (``group``, ``object``, ``material``, ``smoothing``).
    vertex_attributes : mapping str -> (n, ...) array
        Further per-vertex data (PLY properties, USD vertex primvars, colours).
    face_attributes : mapping str -> (m, ...) array
        Further per-face data.
    metadata : mapping
        Format details kept for writing back (header comments, ``mtllib``, PLY extra elements).
    """

    V: np.ndarray
    face_vertices: np.ndarray
    face_sizes: np.ndarray
    uv: np.ndarray | None = None
    face_uv: np.ndarray | None = None
    normals: np.ndarray | None = None
    face_normals: np.ndarray | None = None
    face_sets: FrozenDict = field(default_factory=FrozenDict)
    vertex_attributes: FrozenDict = field(default_factory=FrozenDict)
    face_attributes: FrozenDict = field(default_factory=FrozenDict)
    metadata: FrozenDict = field(default_factory=FrozenDict)

    def __post_init__(self):
        s = object.__setattr__
        V = readonly(self.V, np.float64, 2, "V")
        if V.shape[1] != 3:
            raise ValidationError(f"V must have shape (n, 3), got {V.shape}")
        if not np.isfinite(V).all():
            bad = int(np.flatnonzero(~np.isfinite(V).all(axis=1))[0])
            raise ValidationError(f"vertex {bad} has a non-finite coordinate {V[bad].tolist()}")
        s(self, "V", V)
        fv = readonly(self.face_vertices, np.int64, 1, "face_vertices")
        fs = readonly(self.face_sizes, np.int64, 1, "face_sizes")
        if fs.size and fs.min() < 3:
            bad = int(np.flatnonzero(fs < 3)[0])
            raise ValidationError(f"face {bad} has {fs[bad]} corners; a face needs at least 3")
        if int(fs.sum()) != fv.size:
            raise ValidationError(f"face_sizes add up to {int(fs.sum())} corners but face_vertices has {fv.size}")
        n = V.shape[0]
        if fv.size and (fv.min() < 0 or fv.max() >= n):
            bad = int(np.flatnonzero((fv < 0) | (fv >= n))[0])
            raise ValidationError(f"face corner {bad} refers to vertex {fv[bad]}, mesh has {n} vertices")
        s(self, "face_vertices", fv)
        s(self, "face_sizes", fs)
        for values, index, width, name in (
            ("uv", "face_uv", 2, "uv"),
            ("normals", "face_normals", 3, "normals"),
        ):
            arr, idx = getattr(self, values), getattr(self, index)
            if arr is None:
                if idx is not None:
                    raise ValidationError(f"{index} given without {values}")
                continue
            arr = readonly(arr, np.float64, 2, name)
            if arr.shape[1] != width:
                raise ValidationError(f"{name} must have shape (t, {width}), got {arr.shape}")
            if not np.isfinite(arr).all():
                raise ValidationError(f"{name} holds non-finite values")
            if idx is None:
                if arr.shape[0] != n:
                    raise ValidationError(f"per-vertex {name} has {arr.shape[0]} rows, mesh has {n} vertices")
            else:
                idx = readonly(idx, np.int64, 1, index)
                if idx.size != fv.size:
                    raise ValidationError(f"{index} has {idx.size} entries, faces have {fv.size} corners")
                if idx.size and (idx.min() < -1 or idx.max() >= arr.shape[0]):
                    raise ValidationError(f"{index} refers past the {arr.shape[0]} {name} values")
            s(self, values, arr)
            s(self, index, idx)
        m = fs.size
        sets = {}
        for key, fset in dict(self.face_sets).items():
            if not isinstance(fset, FaceSet):
                fset = FaceSet(*fset)
            if fset.index.size != m:
                raise ValidationError(f"face set {key!r} labels {fset.index.size} faces, mesh has {m}")
            sets[key] = fset
        s(self, "face_sets", FrozenDict(sets))
        s(self, "vertex_attributes", freeze_arrays(self.vertex_attributes, "vertex_attributes"))
        s(self, "face_attributes", freeze_arrays(self.face_attributes, "face_attributes"))
        for key, arr in self.vertex_attributes.items():
            if arr.shape[:1] != (n,):
                raise ValidationError(f"vertex attribute {key!r} has {arr.shape[0] if arr.ndim else 0} rows, mesh has {n} vertices")
        for key, arr in self.face_attributes.items():
            if arr.shape[:1] != (m,):
                raise ValidationError(f"face attribute {key!r} has {arr.shape[0] if arr.ndim else 0} rows, mesh has {m} faces")
        s(self, "metadata", freeze_meta(dict(self.metadata)))

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n_vertices(self):
        return self.V.shape[0]

    @property
    def n_faces(self):
        return self.face_sizes.size

    @cached_property
    def face_offsets(self):
        """(m + 1,) int64: corners of face i are ``face_vertices[face_offsets[i]:face_offsets[i + 1]]``."""
        off = np.zeros(self.face_sizes.size + 1, np.int64)
        np.cumsum(self.face_sizes, out=off[1:])
        off.flags.writeable = False
        return off

    @property
    def is_triangle_mesh(self):
        return bool((self.face_sizes == 3).all())

    # -- triangulation -------------------------------------------------------------------------
    @cached_property
    def _triangulation(self):
        sizes = self.face_sizes
        off = self.face_offsets[:-1]
        ntri = sizes - 2
        tri_face = np.repeat(np.arange(sizes.size, dtype=np.int64), ntri)
        # fan around each polygon's first corner: (c0, c_j, c_j+1) for j = 1 .. size-2
        first = np.repeat(off, ntri)
        j = np.arange(tri_face.size, dtype=np.int64) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
        corners = np.stack([first, first + j, first + j + 1], axis=1)
        F = self.face_vertices[corners]
        F.flags.writeable = False
        tri_face.flags.writeable = False
        corners.flags.writeable = False
        return F, tri_face, corners

    @property
    def F(self):
        """(f, 3) int64 triangles: the polygons fan-triangulated around their first corner, in face order."""
        return self._triangulation[0]

    @property
    def triangle_face(self):
        """(f,) int64: the polygon each triangle of :attr:`F` comes from."""
        return self._triangulation[1]

    @property
    def triangle_corners(self):
        """(f, 3) int64: the corner (index into ``face_vertices``) of each triangle vertex."""
        return self._triangulation[2]

    # -- conveniences --------------------------------------------------------------------------
    @classmethod
    def from_triangles(cls, V, F, **kwargs):
        """Build a mesh from (n, 3) vertices and (f, 3) triangles."""
        F = np.asarray(F, dtype=np.int64)
        if F.ndim != 2 or F.shape[1] != 3:
            raise ValidationError(f"F must have shape (f, 3), got {F.shape}")
        return cls(V, F.reshape(-1), np.full(F.shape[0], 3, np.int64), **kwargs)

    def with_points(self, V):
        """A copy with new vertex positions; faces, UVs, groups and attributes unchanged."""
        V = np.asarray(V, dtype=np.float64)
        if V.shape != self.V.shape:
            raise ValidationError(f"new positions have shape {V.shape}, mesh has {self.V.shape}")
        return dataclasses.replace(self, V=V)

    def polygons(self):
        """List of (size,) int64 arrays, one per face (for writers and small meshes)."""
        return np.split(np.asarray(self.face_vertices), self.face_offsets[1:-1])

    def face_mask(self, group):
        """Boolean (m,) mask of faces in OBJ group (or object) ``group``."""
        for key in ("group", "object"):
            fset = self.face_sets.get(key)
            if fset is not None:
                mask = fset.mask(group)
                if mask.any():
                    return mask
        known = sorted({n for k in ("group", "object") if k in self.face_sets for n in self.face_sets[k].names})
        raise ValidationError(f"no group {group!r} in the mesh; groups: {', '.join(known) or 'none'}")

    def corner_values(self, which):
        """Per-corner values (c, w) of ``'uv'`` or ``'normals'``, NaN where a corner has none."""
        values = getattr(self, which)
        index = self.face_uv if which == "uv" else self.face_normals
        if values is None:
            return None
        if index is None:
            return values[self.face_vertices]
        out = np.full((index.size, values.shape[1]), np.nan)
        ok = index >= 0
        out[ok] = values[index[ok]]
        return out
