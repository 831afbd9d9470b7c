"""Mesh facts and queries: validation, edges, topology (pieces, holes, non-manifold edges), hole filling."""

from .edges import edge_lengths, mean_edge_length, polygon_edges, unique_edges
from .fill_holes import fill_holes
from .topology import boundary_loops, connected_pieces, mesh_topology, non_manifold_edges
from .validate import check_same_topology, same_topology

__all__ = [
    "polygon_edges", "unique_edges", "edge_lengths", "mean_edge_length",
    "boundary_loops", "connected_pieces", "non_manifold_edges", "mesh_topology",
    "fill_holes", "same_topology", "check_same_topology",
]
