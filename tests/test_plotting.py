"""bonepipe.plotting: the display helpers of the render and figures stages."""

import numpy as np
import pytest
from manifold3d import Manifold

from bonepipe.mesh.convert import from_manifold
from bonepipe.plotting import cluster_vertices


def test_cluster_vertices_reduces_a_surface_for_display():
    m = from_manifold(Manifold.sphere(3.0, 192))
    small = cluster_vertices(m, 0.5)
    assert 0 < len(small.faces) < len(m.faces) / 4
    f = np.asarray(small.faces)
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    assert len(np.unique(np.sort(f, axis=1), axis=0)) == len(f)
    # merged vertices stay within a cell of the surface
    r = np.linalg.norm(small.vertices - m.vertices.mean(axis=0), axis=1)
    assert np.all(np.abs(r - 3.0) < 0.5 * np.sqrt(3))
    with pytest.raises(ValueError):
        cluster_vertices(m, 0.0)
