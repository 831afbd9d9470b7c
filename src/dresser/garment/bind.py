"""Garment transfer between bodies of the same topology and pose (Brouet, Sheffer, Boissieux, Cani 2012).

Data flow::

    bind_garment(source_body, source_skeleton, garment)        once per garment
      scaling  = step-1 references (bone + parameter, surface point, offset) of every vertex
      contacts = body vertices under garment faces, layer pairs within the garment (contact.py)
      parts    = small pieces riding rigidly on a host piece (parts.py)
      system   = step-2 stiffness and its factorization (shape.py)
      source   = the source fit's own self-intersections and body/garment crossings (what the repairs leave alone)
    binding.apply(target_body, target_skeleton)                per body (apply.py)
      p^       = step 1 (proportional scaling)
      p~       = step 2: shape-preserving solve with the contacts as penalties
      repairs  = folds, layers, parts, then the body as surfaces until clean (repair.py)
      report   = QA figures (qa.py)
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ValidationError
from ..geometry import mean_edge_length
from ..geometry.edges import polygons_of
from ..geometry.validate import check_near, check_solid
from ..geometry.intersections import mesh_crossings
from ..geometry.pieces import PieceStructure
from ..geometry.pushout import Spreader
from ..geometry.surface import Surface
from ..model import Mesh
from .apply import W_FIT, W_RL
from .contact import find_coverage, find_layers, ring_neighbourhood
from .parts import crossings_per_part, find_rigid_parts
from .qa import qa_spots
from .repair import crossing_keys
from .scaling import bind_garment_scaling
from .shape import ShapeSystem


@dataclass(frozen=True, eq=False)
class GarmentBinding:
    """Everything about a garment on its source body that does not depend on the target body (see module
    docstring); ``k`` garment vertices."""

    source_body: Mesh
    source_skeleton: object
    garment: Mesh
    scaling: object
    tight: np.ndarray
    margin: float
    structure: PieceStructure
    body_edge: float
    skin: Surface  # the source body's surface (targets reuse its topology and hole loops)
    timings: dict
    coverage: object  # body vertices under garment faces (contact.Coverage)
    layers: object  # layer pairs within the garment (contact.Layers)
    parts: object  # small pieces riding on their hosts (parts.RigidParts)
    body_distance: np.ndarray  # (k,) source distance of every garment vertex to the body
    source_self: tuple  # (crossing keys (q,) int64 of the source's own self-intersections, count)
    source_body_crossings: int  # body/garment edge-triangle crossings of the source fit
    source_points: dict  # where the source itself lets skin through cloth and cloth through cloth (QA spots)
    part_crossings: np.ndarray  # (parts,) crossings of every rigid part with the rest in the source
    body_F: np.ndarray = None  # (t, 3) the triangles of the body's skin (every target's too)
    body_skin: dict = None  # how the skin was chosen (report)
    owner: np.ndarray = None  # (k,) the garment of every vertex of an outfit (outfit.py); None: one garment
    rigid: object = None  # stiff pieces moved as scaled copies (rigid.RigidPieces)
    systems: dict = field(default_factory=dict, repr=False)  # (w_rl, w_fit) -> ShapeSystem
    cache: dict = field(default_factory=dict, repr=False)  # topology facts built on first use (edge rings)

    #: left out of a saved binding (:mod:`dresser.binding_file`): the garment's pieces and edge rings follow from
    #: the garment, and are rebuilt from it on loading
    _unsaved = ("structure", "cache")

    def _rebuild_unsaved(self):
        object.__setattr__(self, "structure", PieceStructure.of(self.garment))
        rings2 = ring_neighbourhood(self.garment.F, self.garment.n_vertices, 2)
        object.__setattr__(self, "cache", {("rings", 2): rings2})

    def spreader(self):
        """The repairs' :class:`Spreader` (built once): a push reaches three body edges over its piece, or one and a
        half garment edges on a garment coarser than that (a push must carry the neighbours of the face it
        moves)."""
        if "spreader" not in self.cache:
            E = self.structure.segments
            garment_edge = float(np.linalg.norm(self.garment.V[E[:, 1]] - self.garment.V[E[:, 0]], axis=1).mean())
            radius = max(3.0 * self.body_edge, 1.5 * garment_edge)
            self.cache["spreader"] = Spreader(self.structure, self.garment.V, radius)
        return self.cache["spreader"]

    def system(self, w_rl, w_fit):
        """The step-2 system for these weights (the binding's own for the defaults; built and kept otherwise)."""
        key = (float(w_rl), float(w_fit))
        if key not in self.systems:
            F = self.garment.F
            rows = (F[self.coverage.face], np.concatenate([self.layers.vertex[:, None], F[self.layers.face]], axis=1))
            self.systems[key] = ShapeSystem(self.garment.V, F, tight=self.tight, w_rl=w_rl, w_fit=w_fit, rows=rows)
        return self.systems[key]

    def rings(self, n):
        """(k, k) bool CSR: garment vertices within ``n`` edge rings (cached)."""
        key = ("rings", n)
        if key not in self.cache:
            self.cache[key] = ring_neighbourhood(self.garment.F, self.garment.n_vertices, n)
        return self.cache[key]

    @property
    def n_garments(self):
        """How many garments the binding holds (an outfit: several)."""
        return 1 if self.owner is None else int(self.owner.max()) + 1

    def split(self, result, garments):
        """The meshes of ``result`` (:class:`~dresser.garment.result.GarmentResult`), one per garment of
        ``garments`` (the meshes the binding was made from, in the same order): their topology, groups and UVs,
        the result's positions."""
        from .outfit import split

        garments = list(garments) if isinstance(garments, (list, tuple)) else [garments]
        return [g.with_points(V) for g, V in zip(garments, split(self.owner, result.garment.V))]

    def apply(self, target_body, target_skeleton, *, iterations=25, w_rl=W_RL, w_fit=W_FIT):
        """Transfer onto ``target_body`` (same topology as the source body) posed by ``target_skeleton``. Returns
        :class:`~dresser.garment.result.GarmentResult`; see :func:`dresser.garment.apply.apply`."""
        from .apply import apply

        return apply(self, target_body, target_skeleton, iterations=iterations, w_rl=w_rl, w_fit=w_fit)


def bind_garment(source_body, source_skeleton, garment, *, tight=None, tight_group=None, margin=None,
                 body_group=None, layers=None, rigid="auto", rigid_group=None, owner=None):
    """Bind a garment fitted on ``source_body`` (with ``source_skeleton``) once; apply it to many bodies.

    Parameters
    ----------
    garment : Mesh or list of Mesh
        The garment, or an outfit: several garments worn together, bound as one (:mod:`.outfit`), each result
        split back with :meth:`GarmentBinding.split`.
    layers : sequence of int, optional
        An outfit's garments (their positions in ``garment``) from the inner to the outer layer: decides which lies
        over which wherever two of them meet (default: the source's order, region by region).
    rigid : 'auto' or 'none'
        Whether stiff pieces (shoes, hats, helmets) are found by their shape and moved as scaled copies
        (:mod:`.rigid`).
    rigid_group : str or list of str, optional
        Groups of the garment whose pieces are rigid (with ``rigid='none'`` too).
    owner : (k,) int array, optional
        With ``garment`` an outfit already joined into one mesh (:func:`~dresser.garment.outfit.join`): the garment
        of every vertex.
    tight : sequence of int, optional
        Garment vertices that must hug the body (E_fit).
    tight_group : str, optional
        OBJ group of the garment whose vertices are tight.
    margin : float, optional
        Minimum distance from the skin (eps), in the body's units; default 0.3 x the body's mean edge length
        (2.7 mm on the MakeHuman bodies, in decimetres).
    body_group : str or list of str, optional
        OBJ group(s) of the body that are its skin. Default: found by itself
        (:func:`~dresser.geometry.skin.find_skin`: coincident vertices welded, the large piece the garment lies on;
        eyes, teeth, lashes or another garment delivered in the body's file are left out). Every target body uses
        the same polygons (the bodies share their topology).
    """
    t0 = time.perf_counter()
    from .outfit import join
    from .rigid import find_rigid_pieces

    garments = list(garment) if isinstance(garment, (list, tuple)) else [garment]
    if not garments or not all(isinstance(g, Mesh) for g in garments):
        raise ValidationError("the garment must be a mesh (or a list of meshes: an outfit)")
    if rigid not in ("auto", "none"):
        raise ValidationError(f"rigid must be 'auto' or 'none', got {rigid!r}")
    if owner is not None:
        if len(garments) != 1:
            raise ValidationError("owner is for an outfit already joined into one mesh")
        owner = np.asarray(owner, np.int64)
        if owner.shape != (garments[0].n_vertices,) or (owner.size and (owner.min() < 0 or np.any(np.diff(owner) < 0))):
            raise ValidationError("owner must give every vertex of the joined garment its garment, in order")
        garment, n_garments = garments[0], int(owner.max()) + 1 if owner.size else 1
    else:
        garment, owner = join(garments)
        n_garments = len(garments)
    order = _layer_order(layers, n_garments)
    from ..kernels import available

    available()  # the garment's step 2 runs the compiled kernels: started now, so every check may use them
    check_solid(source_body.V, "source body")
    check_near(garment.V, source_body.V, "the garment", "the source body")
    body_mask, body_skin = _body_skin(source_body, garment, body_group)
    body_F = np.ascontiguousarray(source_body.F[np.flatnonzero(body_mask[source_body.triangle_face])])
    body_edge = mean_edge_length(polygons_of(source_body, body_mask))
    margin = 0.3 * body_edge if margin is None else float(margin)
    if not margin >= 0 or not np.isfinite(margin):
        raise ValidationError(f"margin must be a finite number >= 0, got {margin}")
    idx = np.zeros(0, np.int64)
    if tight is not None:
        idx = np.unique(np.asarray(tight, np.int64))
        if idx.size and (idx.min() < 0 or idx.max() >= garment.n_vertices):
            raise ValidationError(f"tight vertex indices must lie in [0, {garment.n_vertices - 1}]")
    if tight_group is not None:
        faces = garment.face_mask(tight_group)
        corners = np.repeat(faces, garment.face_sizes)
        idx = np.union1d(idx, garment.face_vertices[corners])
    scaling = bind_garment_scaling(source_body, source_skeleton, garment.V, margin=margin, skin_mask=body_mask)
    timings = {"references": time.perf_counter() - t0}
    t = time.perf_counter()
    G_F = garment.F
    from ..parallel import pool

    p = pool()
    # the source's own crossings (the longest bind step) beside the contacts
    source_job = p.submit(_source_checks, source_body.V, body_F, garment.V, G_F) if p is not None else None
    structure = PieceStructure.of(garment)
    groups = [rigid_group] if isinstance(rigid_group, str) else list(rigid_group or ())
    height = float(np.ptp(source_body.V[np.unique(body_F)], axis=0).max())
    stiff = find_rigid_pieces(garment, structure.piece, owner, height,
                              reach=3.0 * body_edge, auto=rigid == "auto", groups=groups)
    parts = find_rigid_parts(garment.V, G_F, structure.piece, reach=3.0 * body_edge, owner=owner,
                             skip=stiff.vertex_mask)
    cover_faces = np.flatnonzero(~parts.vertex_mask[G_F].any(axis=1))
    coverage = find_coverage(source_body.V, body_F, garment.V, G_F, depth=1.5 * body_edge,
                             reach=6.0 * body_edge, faces=cover_faces)
    body_distance = scaling.body.distance(garment.V)
    rings2 = ring_neighbourhood(G_F, garment.n_vertices, 2)
    layers = find_layers(garment.V, G_F, reach=4.0 * body_edge, margin=margin, body=scaling.body,
                         exclude=parts.vertex_mask, neighbourhood=rings2)
    if order is not None:
        from .outfit import ordered_sides

        layers = dataclasses.replace(layers, side=ordered_sides(garment.V, G_F, layers, owner, scaling.body, order))
    timings["contacts"] = time.perf_counter() - t
    t = time.perf_counter()
    # the default weights' system and factorization, once per garment (still beside the source checks)
    rows = (G_F[coverage.face], np.concatenate([layers.vertex[:, None], G_F[layers.face]], axis=1))
    system = ShapeSystem(garment.V, G_F, tight=idx, w_rl=W_RL, w_fit=W_FIT, rows=rows)
    timings["step2_system"] = time.perf_counter() - t
    t = time.perf_counter()
    src_self, src_body_cr = (source_job.result() if source_job is not None
                             else _source_checks(source_body.V, body_F, garment.V, G_F))
    src_body = src_body_cr.count
    timings["source_checks"] = time.perf_counter() - t  # what was left of them after the contacts and the system
    binding = GarmentBinding(source_body, source_skeleton, garment, scaling, idx, margin, structure, body_edge,
                             scaling.body, timings, coverage, layers, parts, body_distance,
                             (np.sort(crossing_keys(src_self, garment.n_vertices, G_F.shape[0])), src_self.count),
                             src_body, qa_spots(source_body.V, garment.V, src_body_cr, src_self),
                             crossings_per_part(parts, garment.V, G_F), body_F, body_skin,
                             owner if n_garments > 1 else None, stiff,
                             systems={(float(W_RL), float(W_FIT)): system}, cache={("rings", 2): rings2})
    return binding


def _layer_order(layers, n):
    """The user's layer order as a list of garment positions (None: the source's), checked."""
    if layers is None:
        return None
    order = [int(i) for i in layers]
    if n < 2:
        raise ValidationError("a layer order is for several garments worn together")
    if len(set(order)) != len(order) or any(i < 0 or i >= n for i in order):
        raise ValidationError(f"the layer order must name distinct garments among the {n}, got {order}")
    return order


def transfer_garment(source_body, source_skeleton, garment, target_body, target_skeleton, **kwargs):
    """One-shot form: ``bind_garment(source_body, source_skeleton, garment, ...).apply(target_body, target_skeleton,
    ...)``: ``iterations``, ``w_rl`` and ``w_fit`` go to the apply, the other options to the binding."""
    apply_keys = {"iterations", "w_rl", "w_fit"}
    apply_kw = {k: kwargs.pop(k) for k in list(kwargs) if k in apply_keys}
    return bind_garment(source_body, source_skeleton, garment, **kwargs).apply(target_body, target_skeleton,
                                                                               **apply_kw)


def _source_checks(body_V, body_F, V, F):
    """The source fit's own self-intersections and body/garment crossings."""
    return mesh_crossings(V, F, compiled=True), mesh_crossings(body_V, body_F, V, F, compiled=True)


def _body_skin(body, garment, group):
    """(polygon mask, report) of the body's skin: the groups named, or the welded piece the garment lies on."""
    from ..geometry.skin import find_skin
    from ..geometry.surface import skin_face_mask

    if group is not None:
        mask = skin_face_mask(body, group)
        names = [group] if isinstance(group, str) else list(group)
        return mask, {"by": "groups", "groups": names, "faces": int(mask.sum())}
    choice = find_skin(body, near=garment.V, near_name="garment vertices", share=0.3)
    return choice.mask, {**choice.report(), "summary": choice.summary()}
