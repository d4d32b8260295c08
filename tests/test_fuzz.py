"""Property-based fuzzing (hypothesis) of what a user hands in: the mesh reader and the configuration.
Whatever the bytes or the values, the answer is a result or a ValueError with a message, never a crash."""

import io

import jsonschema
import numpy as np
import trimesh
import yaml
from conftest import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bonepipe.config as C
from bonepipe.io.mesh import load_mesh

BALL = trimesh.creation.icosphere(2, radius=5.0)
FILES = {}
for suffix in ("stl", "ply", "obj"):
    buf = io.BytesIO()
    BALL.export(buf, file_type=suffix)
    FILES[suffix] = buf.getvalue()

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def read_or_refuse(path):
    try:
        mesh = load_mesh(path)
    except ValueError as error:
        assert str(error) and "\n" not in str(error).strip()
        return None
    assert isinstance(mesh, trimesh.Trimesh) and len(mesh.faces) > 0
    assert mesh.faces.min() >= 0 and mesh.faces.max() < len(mesh.vertices)
    return mesh


@FUZZ
@given(suffix=st.sampled_from(sorted(FILES)), data=st.binary(max_size=2000))
def test_random_bytes_are_read_or_refused(tmp_path, suffix, data):
    path = tmp_path / f"b.{suffix}"
    path.write_bytes(data)
    read_or_refuse(path)


@FUZZ
@given(
    suffix=st.sampled_from(sorted(FILES)),
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=8),
)
def test_truncated_or_corrupted_meshes_are_read_or_refused(tmp_path, suffix, cut, flips):
    data = bytearray(FILES[suffix][: int(len(FILES[suffix]) * cut)])
    for where, value in flips:
        if data:
            data[int(where * (len(data) - 1))] = value
    path = tmp_path / f"b.{suffix}"
    path.write_bytes(bytes(data))
    read_or_refuse(path)


VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=2),
)
DEFAULTS = C.schema_defaults()
KEYS = sorted(DEFAULTS)


@FUZZ
@given(key=st.sampled_from(KEYS), sub=st.text(max_size=12), value=VALUES)
def test_random_config_values_are_accepted_or_refused_before_any_job(key, sub, value):
    base = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    node = DEFAULTS[key]
    if isinstance(node, dict) and node and sub:
        name = sorted(node)[len(sub) % len(node)] if sub[0].isalpha() else sub
        over = {key: {name: value}}
    else:
        over = {key: value}
    cfg = C.with_defaults(C._deep_merge(base, over))
    try:
        jsonschema.Draft202012Validator(C.load_schema()).validate(cfg)
    except jsonschema.ValidationError as error:
        assert error.message
        return
    # a config the schema accepts gives every bone type its settings
    for bone_type in C.bone_types():
        C.bone_type_settings(cfg, bone_type)


ROW = st.fixed_dictionaries(
    {
        "name": st.one_of(st.sampled_from(["T1", "rib_L1", "a b", "x/y", ""]), st.text(max_size=6)),
        "type": st.one_of(st.sampled_from(list(C.bone_types())), st.text(max_size=6)),
        "path": st.text(max_size=10),
        "units": st.one_of(st.sampled_from(["mm", "m", "cm", "inch"]), st.text(max_size=3)),
    },
    optional={"axes": st.text(max_size=4), "bv_tv_target_pct": st.text(max_size=5)},
)


@FUZZ
@given(rows=st.lists(ROW, min_size=1, max_size=4))
def test_random_bone_sheets_are_accepted_or_refused_in_one_line(rows):
    try:
        C.check_bone_sheet(rows, "bones.tsv")
    except ValueError as error:
        msg = str(error)
        assert msg.startswith("bone sheet bones.tsv: ") and "\n" not in msg


def test_the_fuzzed_files_start_as_readable_meshes(tmp_path):
    for suffix, data in FILES.items():
        (tmp_path / f"b.{suffix}").write_bytes(data)
        mesh = read_or_refuse(tmp_path / f"b.{suffix}")
        assert mesh is not None and np.isclose(mesh.volume, BALL.volume, rtol=1e-6)
