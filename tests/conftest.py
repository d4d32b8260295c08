import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
SHARED = ROOT.parent / "shared"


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

    from bonepipe.meshutil import from_manifold
    from bonepipe.prepare import inner_cortical_surface, prepare_bone

    outer = from_manifold(Manifold.sphere(6.0, 72).scale([1.0, 0.8, 0.6]))
    outer, inner, info = prepare_bone(outer, 0.25, "egg")
    anchor = inner_cortical_surface(outer, 0.125, "egg")
    return outer, inner, anchor, info
