"""Progress a user can follow: stages' progress lines with the time left, and a heartbeat for the rest."""

import logging
import re
import time
from types import SimpleNamespace

from bonepipe.logs import progress_reporter, start_heartbeat


def test_progress_lines_give_the_fraction_and_the_time_left(caplog, monkeypatch):
    import bonepipe.logs

    clock = iter([100.0, 100.0, 110.0, 120.0])  # the reporter's start, then one call every 10 s
    monkeypatch.setattr(bonepipe.logs, "time", SimpleNamespace(time=lambda: next(clock)))
    report = progress_reporter("thin", every_s=5.0)
    with caplog.at_level(logging.INFO, logger="bonepipe"):
        report(0, 4)
        report(1, 4)
        report(2, 4)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[-2] == "thin: 1/4 blocks (25 %), about 30 s left"  # 10 s a block, 3 to go
    assert lines[-1] == "thin: 2/4 blocks (50 %), about 20 s left"


def test_heartbeat_logs_while_a_stage_runs_and_stops(caplog):
    with caplog.at_level(logging.INFO, logger="bonepipe"):
        stop = start_heartbeat("assemble", every_s=0.05)
        time.sleep(0.3)
        stop.set()
        time.sleep(0.1)
        n = len(caplog.records)
        time.sleep(0.15)
    beats = [r.getMessage() for r in caplog.records]
    assert len(beats) >= 3 and len(caplog.records) == n  # it beat, and stopped when told
    assert all(re.fullmatch(r"assemble: running for \d+ s \(peak memory \d+ MB\)", b) for b in beats)
