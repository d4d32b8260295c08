"""File formats: bonepipe.io.ply, bonepipe.io.mesh and bonepipe.io.files (the atomic writer)."""

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from bonepipe.io.files import atomic_write, read_json, save_npz, write_json
from bonepipe.io.mesh import load_mesh, load_mesh_with_flags, save_mesh, save_mesh_with_flags
from bonepipe.io.ply import ply_face_count, read_ply_arrays, write_ply_arrays
from bonepipe.mesh.convert import from_manifold


def sphere(r, n=96):
    return from_manifold(Manifold.sphere(r, n))


# ---------------------------------------------------------------- ply
def test_ply_written_in_float32_only_when_lossless(tmp_path):
    exact = sphere(5.0)
    exact.vertices = exact.vertices.astype(np.float32).astype(np.float64)
    fine = trimesh.Trimesh(exact.vertices + 1e-9, exact.faces, process=False)
    for mesh, word in ((exact, b"property float x"), (fine, b"property double x")):
        path = tmp_path / "m.ply"
        save_mesh(mesh, path)
        assert word in path.read_bytes()[:400]
        back = load_mesh(path)
        assert back.vertices.dtype == np.float64
        assert np.array_equal(back.vertices, mesh.vertices) and np.array_equal(back.faces, mesh.faces)
    assert (tmp_path / "m.ply").stat().st_size > len(exact.vertices) * 24


def test_ply_arrays_round_trip_with_quality(tmp_path):
    m = sphere(1.0, 24)
    quality = np.linspace(0.0, 1.0, len(m.vertices))
    path = tmp_path / "q.ply"
    write_ply_arrays(path, m.vertices, m.faces, quality)
    vertices, faces, extra = read_ply_arrays(path)
    assert np.array_equal(vertices, m.vertices) and np.array_equal(faces, m.faces)
    assert np.array_equal(extra["quality"], quality)
    # another layout (ASCII) is not read here: the caller falls back to a general reader
    ascii_path = tmp_path / "a.ply"
    ascii_path.write_bytes(trimesh.exchange.ply.export_ply(m, encoding="ascii"))
    assert read_ply_arrays(ascii_path) is None


def test_ply_written_in_blocks_is_the_same_file(tmp_path):
    """Records packed a few rows at a time give the bytes of one whole-array pass (float and double
    coordinates, with and without quality, an empty mesh)."""
    m = sphere(1.0, 24)
    exact = m.vertices.astype(np.float32).astype(np.float64)
    quality = np.linspace(0.0, 1.0, len(m.vertices))
    cases = [(m.vertices, m.faces, None), (exact, m.faces, quality), (np.zeros((0, 3)), np.zeros((0, 3), int), None)]
    for i, (vertices, faces, q) in enumerate(cases):
        whole, blocks = tmp_path / f"whole{i}.ply", tmp_path / f"blocks{i}.ply"
        write_ply_arrays(whole, vertices, faces, q, block=10**9)
        write_ply_arrays(blocks, vertices, faces, q, block=7)
        assert whole.read_bytes() == blocks.read_bytes()
        if len(faces):
            back_v, back_f, _ = read_ply_arrays(blocks)
            assert np.array_equal(back_v, vertices) and np.array_equal(back_f, faces)


def test_ply_parts_are_the_file_of_their_concatenation(tmp_path):
    """A surface written as parts (one of them with its faces reversed) is the file of the stacked
    vertices and offset faces, byte for byte, in any block size."""
    from bonepipe.io.ply import write_ply_parts

    a, b = sphere(1.0, 16), sphere(2.0, 24)
    faces_b = np.asarray(b.faces)[:, ::-1]
    joined_v = np.vstack([a.vertices, b.vertices])
    joined_f = np.vstack([a.faces, faces_b + len(a.vertices)])
    write_ply_arrays(tmp_path / "joined.ply", joined_v, joined_f)
    for block in (5, 10**9):
        write_ply_parts(tmp_path / "parts.ply", [(a.vertices, a.faces), (b.vertices, faces_b)], block=block)
        assert (tmp_path / "parts.ply").read_bytes() == (tmp_path / "joined.ply").read_bytes()


def test_ply_face_count_reads_the_header(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    for encoding in ("binary", "ascii"):
        path = tmp_path / f"{encoding}.ply"
        path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding=encoding))
        assert ply_face_count(path) == len(mesh.faces) == 320
    points = tmp_path / "points.ply"
    points.write_bytes(trimesh.exchange.ply.export_ply(trimesh.PointCloud(mesh.vertices)))
    assert ply_face_count(points) is None


# ---------------------------------------------------------------- mesh
def test_load_mesh_errors(tmp_path):
    with pytest.raises(ValueError, match="file not found"):
        load_mesh(tmp_path / "none.stl")
    bad = tmp_path / "bad.xyz"
    bad.write_text("x")
    with pytest.raises(ValueError, match="unsupported"):
        load_mesh(bad)
    with pytest.raises(ValueError, match="units"):
        load_mesh(bad.with_suffix(".stl"), "inch")


def test_mesh_with_flags_round_trip(tmp_path):
    m = sphere(1.0, 24)
    flags = np.zeros(len(m.vertices), bool)
    flags[::3] = True
    path = tmp_path / "clip.ply"
    save_mesh_with_flags(m, flags, path)
    back, back_flags = load_mesh_with_flags(path)
    assert np.array_equal(back.vertices, m.vertices) and np.array_equal(back.faces, m.faces)
    assert np.array_equal(back_flags, flags)
    # a PLY without flags reads as none flagged
    save_mesh(m, tmp_path / "plain.ply")
    _, none = load_mesh_with_flags(tmp_path / "plain.ply")
    assert not none.any() and len(none) == len(m.vertices)


# ---------------------------------------------------------------- files
def test_atomic_write_failure_leaves_no_file_and_no_partial(tmp_path):
    target = tmp_path / "sub" / "out.nii.gz"
    with pytest.raises(RuntimeError, match="died"), atomic_write(target) as tmp:
        assert tmp.name == "out.partial.nii.gz" and tmp.parent == target.parent  # suffixes kept
        tmp.write_bytes(b"half a volume")
        raise RuntimeError("died half way")
    assert not target.exists()
    assert list(target.parent.iterdir()) == []
    # an existing output is left as it was
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_write(target) as tmp:
        tmp.write_bytes(b"new, unfinished")
        raise RuntimeError("died again")
    assert target.read_bytes() == b"old"
    assert list(target.parent.iterdir()) == [target]


def test_atomic_write_success_replaces_the_file(tmp_path):
    target = tmp_path / "info"
    target.write_text("old")
    with atomic_write(target) as tmp:
        assert tmp.name == "info.partial"
        tmp.write_text("new")
        assert target.read_text() == "old"  # not in place until the block succeeds
    assert target.read_text() == "new"
    assert list(tmp_path.iterdir()) == [target]


def test_failed_mesh_write_leaves_nothing(tmp_path, monkeypatch):
    import bonepipe.io.mesh

    def dies_half_way(path, vertices, faces, quality=None):
        with open(path, "wb") as fh:
            fh.write(b"ply\nformat binary_little_endian 1.0\n")
        raise OSError("disk full")

    monkeypatch.setattr(bonepipe.io.mesh, "write_ply_arrays", dies_half_way)
    path = tmp_path / "m.ply"
    path.write_bytes(b"previous")
    with pytest.raises(OSError, match="disk full"):
        save_mesh(sphere(1.0, 16), path)
    with pytest.raises(OSError, match="disk full"):
        save_mesh_with_flags(sphere(1.0, 16), np.zeros(1, bool), tmp_path / "f.ply")
    assert list(tmp_path.iterdir()) == [path] and path.read_bytes() == b"previous"


def test_json_and_npz(tmp_path):
    data = {"a": np.float32(1.5), "b": np.arange(3), "c": {"d": np.int64(7)}}
    write_json(data, tmp_path / "x.json")
    assert read_json(tmp_path / "x.json") == {"a": 1.5, "b": [0, 1, 2], "c": {"d": 7}}
    with pytest.raises(TypeError):
        write_json({"bad": object()}, tmp_path / "y.json")
    assert not (tmp_path / "y.json").exists() and not (tmp_path / "y.partial.json").exists()
    save_npz(tmp_path / "g.npz", G=np.ones((2, 2), np.float32), level=np.float64(0.25))
    with np.load(tmp_path / "g.npz") as f:
        assert f["G"].dtype == np.float32 and float(f["level"]) == 0.25
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.npz", "x.json"]


def test_load_mesh_reads_gzipped_surfaces(tmp_path):
    import gzip

    m = sphere(5.0, 48)
    for suffix in (".obj", ".stl", ".ply"):
        plain = tmp_path / f"b{suffix}"
        m.export(plain)
        packed = tmp_path / f"b{suffix}.GZ"  # any case, like the format's suffix
        packed.write_bytes(gzip.compress(plain.read_bytes()))
        a, b = load_mesh(plain, "mm"), load_mesh(packed, "mm")
        assert np.array_equal(a.faces, b.faces) and np.array_equal(a.vertices, b.vertices), suffix
        assert b.is_watertight and b.volume == pytest.approx(m.volume)
    assert load_mesh(tmp_path / "b.obj.GZ", "m").volume == pytest.approx(m.volume * 1e9)
    bad = tmp_path / "bad.obj.gz"
    bad.write_bytes(b"not gzip")
    with pytest.raises(ValueError, match="bad.obj.gz: cannot be read as a mesh"):
        load_mesh(bad)
    with pytest.raises(ValueError, match=r"unsupported mesh format '\.xyz\.gz'"):
        load_mesh(tmp_path / "b.xyz.gz")
    with pytest.raises(ValueError, match=r"unsupported mesh format '\.gz'"):
        load_mesh(tmp_path / "b.gz")


def test_load_mesh_arrays_is_load_mesh_with_int32_faces(tmp_path):
    from bonepipe.io.mesh import load_mesh_arrays

    mesh = trimesh.creation.icosphere(subdivisions=2)
    save_mesh(mesh, tmp_path / "own.ply")  # bonepipe's PLY: read straight into the arrays
    mesh.export(tmp_path / "other.stl")  # any other file: through load_mesh
    for name in ("own.ply", "other.stl"):
        vertices, faces = load_mesh_arrays(tmp_path / name)
        ref = load_mesh(tmp_path / name)
        assert faces.dtype == np.int32 and vertices.dtype == np.float64
        assert np.array_equal(faces, ref.faces) and np.array_equal(vertices, ref.vertices)
    with pytest.raises(ValueError, match="not found"):
        load_mesh_arrays(tmp_path / "missing.ply")
