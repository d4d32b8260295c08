"""Wall-time requests per stage from a bone's size (the rules' ``runtime``, minutes, for a cluster's scheduler).

A stage's time grows about linearly with the bone's trabecular volume TV (its
meshes and grids do). Each rate is the largest seconds per cm^3 of TV measured
for the stage on the 2-core development machine over the built-in torso's
bones (docs/performance.md, the per-bone tables of issue 17), the request is
:data:`SAFETY` times that (slower or shared cluster cores), at least
:data:`FLOOR_MIN`, and grows with the attempt number like the memory.
"""

from __future__ import annotations

import math

# stage: largest measured seconds per cm^3 of TV (T6, rib_L6, clavicle_L, sternum, L1-L5, scapulae, T9)
RATE_S_PER_CM3 = {
    "prepare": 0.5,
    "field": 1.0,
    "iso": 1.0,
    "clip": 7.4,
    "repair": 4.7,
    "thin": 19.6,
    "tune": 19.6,  # thinning and splitting by genus: thin's scale (without a Conn.D target it only links)
    "assemble": 12.1,
    "render": 3.1,
    "voxelize": 4.4,
    "validate": 5.6,
}
SAFETY = 3.0
FLOOR_MIN = 10
STARTUP_S = 30.0  # the libraries' import and the mesh's reading, whatever the size


def estimate_runtime_min(stage: str, shape: dict | None, *, attempt: int = 1) -> int:
    """Wall time (minutes) to request for one bone's stage.

    Parameters
    ----------
    stage : str
        Rule name; stages without a rate get :data:`FLOOR_MIN`.
    shape : dict or None
        The bone's ``shape.json`` (``tv_mm3``); None before it exists (the floor).
    attempt : int
        Snakemake attempt number (retries get proportionally more).

    Returns
    -------
    int
        Minutes, rounded up.

    Raises
    ------
    ValueError
        If ``attempt`` is below 1 or TV is negative.
    """
    if attempt < 1:
        raise ValueError(f"attempt must be at least 1, got {attempt}")
    minutes = float(FLOOR_MIN)
    if shape is not None and stage in RATE_S_PER_CM3:
        tv_cm3 = float(shape["tv_mm3"]) / 1000.0
        if tv_cm3 < 0:
            raise ValueError(f"{stage}: negative TV {tv_cm3} cm^3")
        minutes = max(minutes, SAFETY * (STARTUP_S + RATE_S_PER_CM3[stage] * tv_cm3) / 60.0)
    return int(math.ceil(minutes * attempt))
