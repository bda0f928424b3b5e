"""Make an extracted surface a clean closed 2-manifold, as viewers load it: no pinched or coincident vertices,
no floating specks.

Marching cubes gives a closed mesh whose faces are distinct sheets, but where a thin wall touches itself two
sheets can share a vertex (a pinch: the vertex's faces form several fans) or hold distinct vertices at one
position (the SDF exactly zero at a grid point). Loaders that merge vertices by position (trimesh's defaults,
Blender's "merge by distance") then glue the sheets: edges with four faces, a mesh that is no longer
watertight. ``manifold_surface`` splits every pinched vertex into one vertex per fan and moves every vertex that
shares its position with another a small step towards the centre of its own one-ring (into its own sheet), so
that no merge can glue them again; then it drops the connected components smaller than a fraction of the
surface (floating specks of an imperfect SDF).
"""

from __future__ import annotations

import numpy as np

#: Components whose bounding-box diagonal is below this fraction of the whole surface's are dropped.
MIN_COMPONENT_FRACTION = 0.05
#: A vertex that shares its position moves this fraction of the way to its one-ring's centroid.
SEPARATION_STEP = 0.05


def _connected(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Labels (n,) of the connected components of the graph with edges a[i] - b[i]."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def split_pinched_vertices(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Give each fan of faces around a vertex its own vertex: (V', 3) vertices (copies appended), (F, 3) faces.

    Two corners of one vertex belong to one fan when their faces share an edge through that vertex.
    """
    F = np.asarray(faces, dtype=np.int64)
    n_corners = F.size
    corner_v = F.reshape(-1)
    corner_next = F[:, [1, 2, 0]].reshape(-1)
    corner_prev = F[:, [2, 0, 1]].reshape(-1)
    ids = np.arange(n_corners)
    n_vertices = max(len(vertices), int(F.max()) + 1 if F.size else 0)
    key = np.concatenate([corner_v * n_vertices + corner_next, corner_v * n_vertices + corner_prev])
    cid = np.concatenate([ids, ids])
    order = np.argsort(key, kind="stable")
    key, cid = key[order], cid[order]
    same = key[1:] == key[:-1]
    labels = _connected(n_corners, cid[:-1][same], cid[1:][same])
    # a fan is a component of corners; each vertex keeps its first fan, its other fans get new vertices
    fan_vertex = np.full(n_corners, -1, dtype=np.int64)
    fan_vertex[labels] = corner_v  # every corner of one fan sits at the same vertex
    fans = np.unique(labels)
    fans = fans[np.argsort(fan_vertex[fans], kind="stable")]
    owner = fan_vertex[fans]
    first = np.ones(len(fans), dtype=bool)
    first[1:] = owner[1:] != owner[:-1]
    new_of_fan = np.empty(n_corners, dtype=np.int64)
    new_of_fan[fans] = owner
    extra = fans[~first]
    new_of_fan[extra] = len(vertices) + np.arange(len(extra))
    V = np.asarray(vertices, dtype=np.float64)
    V = np.concatenate([V, V[fan_vertex[extra]]])
    return V, new_of_fan[labels].reshape(F.shape)


def separate_coincident_vertices(
    vertices: np.ndarray, faces: np.ndarray, tol: float, step: float = SEPARATION_STEP
) -> np.ndarray:
    """Move every vertex closer than ``tol`` to another one ``step`` of the way to its one-ring's centroid.

    Returns the new (V, 3) vertices; faces are unchanged. Repeated (with a doubled step) while pairs remain.
    """
    from scipy.spatial import cKDTree

    V = np.asarray(vertices, dtype=np.float64).copy()
    F = np.asarray(faces, dtype=np.int64)
    for _ in range(4):
        pairs = cKDTree(V).query_pairs(tol, output_type="ndarray")
        if len(pairs) == 0:
            break
        moving = np.unique(pairs.reshape(-1))
        is_moving = np.zeros(len(V), dtype=bool)
        is_moving[moving] = True
        near = F[is_moving[F].any(axis=1)]  # the faces around the moving vertices
        centre = np.concatenate([near[:, 0], near[:, 1], near[:, 2]])
        others = np.concatenate([near[:, [1, 2]], near[:, [2, 0]], near[:, [0, 1]]])
        counts = np.bincount(centre, minlength=len(V))
        ring = (
            np.stack(
                [np.bincount(centre, V[others, d].sum(axis=1), minlength=len(V)) for d in range(3)], axis=1
            )
            / np.maximum(2 * counts, 1)[:, None]
        )
        V[moving] += step * (ring[moving] - V[moving])
        step *= 2
    return V


def remove_small_components(
    vertices: np.ndarray, faces: np.ndarray, min_fraction: float = MIN_COMPONENT_FRACTION
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop face-connected components whose bbox diagonal is below ``min_fraction`` of the surface's.

    The largest component is always kept. Returns (vertices, faces, kept) with unreferenced vertices removed;
    ``kept`` (V',) indexes the input vertices.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    labels = _connected(len(V), np.concatenate([F[:, 0], F[:, 1]]), np.concatenate([F[:, 1], F[:, 2]]))
    face_label = labels[F[:, 0]]
    n = labels.max() + 1 if len(labels) else 0
    used = np.unique(F.reshape(-1))
    order = used[np.argsort(labels[used], kind="stable")]
    starts = np.flatnonzero(np.r_[True, labels[order][1:] != labels[order][:-1]])
    comp = labels[order][starts]
    extent = np.maximum.reduceat(V[order], starts) - np.minimum.reduceat(V[order], starts)
    diag = np.zeros(n)
    diag[comp] = np.linalg.norm(extent, axis=1)
    whole = float(np.linalg.norm(V[used].max(0) - V[used].min(0))) if len(used) else 0.0
    keep_label = diag >= min_fraction * whole
    face_count = np.bincount(face_label, minlength=n)
    keep_label[np.argmax(face_count)] = True
    F = F[keep_label[face_label]]
    kept = np.unique(F.reshape(-1))
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return V[kept], remap[F], kept


def manifold_surface(
    vertices: np.ndarray,
    faces: np.ndarray,
    min_component_fraction: float = MIN_COMPONENT_FRACTION,
    tol: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A closed marching-cubes surface made safe to load with vertex merging (module docstring).

    vertices (V, 3), faces (F, 3) -> vertices (V', 3), faces (F', 3). ``tol``: positions closer than this are
    "coincident" (default 1e-6 of the bbox diagonal: far above any loader's merge tolerance in float32/float64,
    far below a marching-cubes cell). Degenerate faces (a repeated vertex) are dropped first.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(F) == 0:
        return V, F
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    V, F = split_pinched_vertices(V, F)
    if tol is None:
        tol = 1e-6 * max(float(np.linalg.norm(V.max(0) - V.min(0))), 1e-12)
    V = separate_coincident_vertices(V, F, tol)
    V, F, _ = remove_small_components(V, F, min_component_fraction)
    return V, F


__all__ = [
    "MIN_COMPONENT_FRACTION",
    "manifold_surface",
    "remove_small_components",
    "separate_coincident_vertices",
    "split_pinched_vertices",
]
