"""The face counts of the stages' mesh inputs, as the stage summaries record them.

The meshes between stages are temporary; when a run's benchmark table is made
(or its jobs recorded for the memory model's tests), the face count each
rule's ``mem_mb`` read from its input mesh is found in the ``work/*.json``
summary of the stage that made that mesh.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..io.files import read_json

# each stage's mesh input as the stage summaries record its face count (the temporary meshes are
# gone when the table is made): the count the rule's mem_mb read from the mesh itself
# (rules/common.smk, MESH_INPUT)
INPUT_FACES = {
    "clip": ("clip.json", ("boolean", "input_faces")),
    "thin": ("repair.json", ("n_faces",)),
    "assemble": ("assemble.json", ("boolean", "input_faces")),
    "render": ("assemble.json", ("trabecular", "n_faces")),
    "voxelize": ("assemble.json", ("trabecular", "n_faces")),
    "validate": ("assemble.json", ("trabecular", "n_faces")),
}


def recorded_input_faces(work_dir: str | os.PathLike, stage: str) -> int | None:
    """Faces of ``stage``'s mesh input as recorded in a bone's ``work/`` summaries (None if not).

    Parameters
    ----------
    work_dir : path-like
        The bone's ``results/{bone}/work`` directory.
    stage : str
        Rule name.

    Returns
    -------
    int or None
        The face count, or None for a stage without a mesh input or a summary
        not (yet) written.
    """
    if stage not in INPUT_FACES:
        return None
    name, keys = INPUT_FACES[stage]
    path = Path(work_dir) / name
    if not path.exists():
        return None
    value = read_json(path)
    for key in keys:
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return int(value) if value is not None else None
