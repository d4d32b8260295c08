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


def test_the_torso_figure_draws_a_bone_from_its_own_frame(tmp_path):
    import trimesh
    from PIL import Image

    from bonepipe.plotting import render_torso

    # a bone with a spur to its front left, in LAS+, and the same bone written in LPS+ (y negated,
    # winding kept outward)
    spur = trimesh.creation.box((10, 30, 10), transform=trimesh.transformations.translation_matrix((8, 15, 10)))
    las = trimesh.util.concatenate([trimesh.creation.box((20, 10, 40)), spur])
    lps = trimesh.Trimesh(las.vertices * [1.0, -1.0, 1.0], las.faces[:, ::-1], process=False)
    las.export(tmp_path / "las.ply")
    lps.export(tmp_path / "lps.ply")
    images = []
    for name, code in (("las", "LAS"), ("lps", "LPS")):
        render_torso(
            {name: str(tmp_path / f"{name}.ply")}, tmp_path / f"{name}.png", size=(200, 240), axes={name: code}
        )
        images.append(np.asarray(Image.open(tmp_path / f"{name}.png")))
    assert images[0].shape == images[1].shape and np.array_equal(images[0], images[1])
    # read as LAS, the LPS file is seen from behind: another picture
    render_torso({"lps": str(tmp_path / "lps.ply")}, tmp_path / "wrong.png", size=(200, 240))
    wrong = np.asarray(Image.open(tmp_path / "wrong.png"))
    assert not np.array_equal(images[0], wrong)
