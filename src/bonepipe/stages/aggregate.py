"""Stage aggregate: one row per bone, ``results/morphometry.csv`` (:func:`morphometry_table`)."""

from __future__ import annotations

import logging

import pandas as pd

log = logging.getLogger("bonepipe")


def morphometry_table(metrics: list[dict]) -> pd.DataFrame:
    """The scalar metrics of every bone, with the voxel metrics as ``voxel<method>:<metric>`` columns.

    Parameters
    ----------
    metrics : list of dict
        The bones' ``metrics.json`` contents (:func:`bonepipe.stages.validate.measure_bone`).

    Returns
    -------
    DataFrame
        One row per bone, ``bone`` first.
    """
    rows = []
    for m in metrics:
        row = {k: v for k, v in m.items() if not isinstance(v, (dict, list))}
        for method, values in m.get("voxel", {}).items():
            if isinstance(values, dict):
                row.update({f"voxel{method}:{k}": v for k, v in values.items() if isinstance(v, (int, float))})
        rows.append(row)
    df = pd.DataFrame(rows)
    cols = ["bone"] + [c for c in df.columns if c != "bone"]
    log.info("aggregate: %d bones", len(df))
    return df[cols]
