"""3-D bounding boxes in the canonical frame and their projections."""

from __future__ import annotations

import numpy as np


def box_corners(size: np.ndarray) -> np.ndarray:
    """Extents (3,) -> the 8 corners (8, 3) of the axis-aligned box centred at the origin.

    Corner order: index bits (x, y, z) = (i >> 2 & 1, i >> 1 & 1, i & 1), bit 1 meaning the +half side.
    """
    half = np.asarray(size, dtype=np.float64) / 2.0
    signs = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=np.float64) * 2 - 1
    return signs * half


#: Corner-index pairs of the 12 box edges for the ``box_corners`` order.
BOX_EDGES: tuple[tuple[int, int], ...] = tuple(
    (i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1
)
