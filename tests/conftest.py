import logging
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
SHARED = ROOT.parent / "shared"


def snakemake(workdir, *args, **kw):
    """Run the workflow's Snakefile in ``workdir`` (the venv's tools on PATH); the completed process."""
    import subprocess

    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(ROOT / "Snakefile"), "--directory", str(workdir)]
    return subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, env=env, **kw)


@pytest.fixture(scope="session")
def built_test_torso(tmp_path_factory):
    """config/test.yaml built with ``--cores 2`` (the workflow tests' and the cluster test's local run):
    its directory and its bones."""
    import yaml

    work = tmp_path_factory.mktemp("torso_test")
    config = ROOT / "config" / "test.yaml"
    res = snakemake(work, "--configfile", config, "--cores", 2, "--resources", "mem_mb=20000", cwd=work)
    assert res.returncode == 0, res.stderr[-5000:]
    return work, yaml.safe_load(config.read_text())["include"]


# the test field: Eq. (1) over the egg with the paper's grid (tests override what they vary)
FIELD = {
    "global_seed": 1,
    "bone": "egg",
    "n_waves": 500,
    "wavelength_mm": 0.75,
    "spectral_width": 0.15,
    "cone_half_angle_deg": None,
    "samples_per_mm": 5.0,
    "buffer_mm": 0.5,
    "volume_fraction": 0.5,
    "restrict_to_bone": True,
}


def egg_field(inner, **over):
    """:func:`bonepipe.stages.field.generate_field` of ``inner`` with :data:`FIELD`, ``over`` replacing keys."""
    from bonepipe.stages.field import generate_field

    return generate_field(inner, **{**FIELD, **over})


def shared_path(*parts) -> Path:
    """A path under ../shared; skip when it is absent, fail under CI."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{path} is missing (required under CI)")
        pytest.skip(f"{path} not available")
    return path


@pytest.fixture(scope="session")
def egg_bone():
    """A small ellipsoidal bone (semi-axes 6, 4.8, 3.6 mm): outer, inner, anchor surfaces."""
    from manifold3d import Manifold

    from bonepipe.mesh.convert import from_manifold
    from bonepipe.stages.prepare import prepare_bone

    outer = from_manifold(Manifold.sphere(6.0, 72).scale([1.0, 0.8, 0.6]))
    return prepare_bone(outer, thickness_mm=0.25, bone="egg")


def thin_egg(inner, anchor, rule=None, **field):
    """An egg's field through iso, clip, repair and thin (proportional rule, s = 0.45, 0.1 mm grid,
    one pass): the repaired cut surface, the thinned surface and thin's info. ``rule`` overrides
    thin's settings, ``field`` :data:`FIELD`."""
    from bonepipe.stages.clip import clip_to_bone
    from bonepipe.stages.iso import extract_isosurface
    from bonepipe.stages.repair import repair_surface
    from bonepipe.stages.thin import thin_trabecular

    f = egg_field(inner, **field)
    solid = extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], f["level"])
    cut, flags, _ = clip_to_bone(solid, anchor, band_min_faces=12_000_000, bone="egg")
    cut, flags, _ = repair_surface(cut, flags, bone="egg")
    rule = {
        "target_mm": 0.15,
        "mode": "proportional",
        "keep_fraction": 0.45,
        "rays": 30,
        "cone_deg": 120.0,
        "sdf_sample_mm": 0.1,
        "spacing_mm": 0.1,
        "max_passes": 1,
        "tolerance": 0.05,
    } | (rule or {})
    thinned, info = thin_trabecular(cut, flags, anchor, f["q"], f["theta"], f["level"], **rule)
    return cut, thinned, info


@pytest.fixture(scope="session")
def egg_pipeline(egg_bone):
    """The egg through field, iso, clip, repair and thin (500 waves, proportional rule, s = 0.45):
    outer, inner, anchor, the repaired cut surface, the thinned surface and thin's info."""
    outer, inner, anchor, _ = egg_bone
    cut, thinned, info = thin_egg(inner, anchor)
    return outer, inner, anchor, cut, thinned, info


@pytest.fixture(scope="session")
def egg_assembled(egg_pipeline):
    """The egg's four compartments (whole-surface Booleans): outer, inner, meshes, assemble's info."""
    from bonepipe.stages.assemble import assemble_bone

    outer, inner, _, _, thinned, _ = egg_pipeline
    meshes, info = assemble_bone(outer, inner, thinned, band_min_faces=3_000_000, bone="egg")
    return outer, inner, meshes, info


@pytest.fixture(autouse=True)
def _bonepipe_logger_released():
    """A stage's CLI run in the test process binds the bonepipe logger to the test's captured
    stderr (bonepipe.logs.configure_logging): that stream is closed after the test, so the handlers go too."""
    yield
    logger = logging.getLogger("bonepipe")
    for handler in logger.handlers[:]:
        logger.removeHandler(handler)
        handler.close()
