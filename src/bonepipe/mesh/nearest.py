"""Nearest-point queries on large point sets (pykdtree).

pykdtree answers the nearest-neighbour queries of the thinning stage and the
shape diameter 1.7 x faster than scipy's cKDTree on one thread, with the same
indices and distances (measured on T6: 2 M queries against its 2.4 M iso-surface
vertices). Its queries run in OpenMP threads: the CLI sets ``OMP_NUM_THREADS``
to 1 unless it is set, because bonepipe's stages parallelize explicitly
(``--threads``) and two jobs share the cores.
"""

from __future__ import annotations

import numpy as np


class NearestPoints:
    """Index of the nearest of a fixed set of points (3-D, mm), for many query points.

    Parameters
    ----------
    points : ndarray (n, 3)
        The points searched (copied as C-contiguous float64).

    Raises
    ------
    ValueError
        If there is no point or the array is not (n, 3).
    """

    def __init__(self, points: np.ndarray):
        from pykdtree.kdtree import KDTree

        self.points = np.ascontiguousarray(points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] != 3 or len(self.points) == 0:
            raise ValueError(f"need a non-empty (n, 3) array of points, got shape {self.points.shape}")
        self.n = len(self.points)
        self._tree = KDTree(self.points)

    def nearest(self, query: np.ndarray) -> np.ndarray:
        """Index (int64) of the nearest point to each query point (n, 3); an empty query gives none."""
        query = np.ascontiguousarray(query, dtype=np.float64).reshape(-1, 3)
        if len(query) == 0:
            return np.zeros(0, np.int64)
        _, index = self._tree.query(query, k=1)
        return index.astype(np.int64)

    def distances(self, query: np.ndarray, upper_bound_mm: float) -> np.ndarray:
        """Distance (mm) from each query point (n, 3) to the nearest point, inf beyond ``upper_bound_mm``.

        The bound prunes the search: points far from every point cost little.
        """
        query = np.ascontiguousarray(query, dtype=np.float64).reshape(-1, 3)
        if len(query) == 0:
            return np.zeros(0)
        dist, _ = self._tree.query(query, k=1, distance_upper_bound=float(upper_bound_mm))
        return dist.astype(np.float64)
