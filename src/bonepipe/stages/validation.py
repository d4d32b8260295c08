"""Stage validation: per bone type, the model's means beside the empirical ranges of the
reference paper's Tables 2-6 (:func:`validate_against_targets`)."""

from __future__ import annotations

import logging

import pandas as pd

from ..morphometry.targets import validation_markdown, validation_table

log = logging.getLogger("bonepipe")


def validate_against_targets(morphometry: pd.DataFrame, targets: dict) -> tuple[pd.DataFrame, str]:
    """The validation table and its Markdown summary.

    Parameters
    ----------
    morphometry : DataFrame
        ``results/morphometry.csv``.
    targets : dict
        ``config/targets.yaml``: empirical range and source per bone type and metric.

    Returns
    -------
    table : DataFrame
        One row per bone type and metric (:func:`bonepipe.morphometry.targets.validation_table`).
    markdown : str
        The same as Markdown tables, one per bone type, with the reference
        paper's Table 1 connectivity (genus / BV) under each standard Conn.D.
    """
    table = validation_table(morphometry, targets)
    log.info("validation: %d of %d cells inside the empirical ranges", int(table["inside"].sum()), len(table))
    return table, validation_markdown(table, morphometry)
