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


def test_a_stage_of_steps_logs_each_step_with_the_fraction_done_and_the_time_left(caplog, monkeypatch):
    import bonepipe.logs
    from bonepipe.logs import stage_steps

    now = {"t": 100.0}
    monkeypatch.setattr(bonepipe.logs, "time", SimpleNamespace(time=lambda: now["t"]))
    step = stage_steps("assemble", {"read": 0.1, "Booleans": 0.6, "write": 0.3})
    with caplog.at_level(logging.INFO, logger="bonepipe"):
        step("read")
        now["t"] = 110.0  # the read took 10 s: 0.1 of the stage, so 100 s in all
        step("Booleans")
        now["t"] = 140.0  # half-way through the Booleans' expected 60 s
        fraction, name = bonepipe.logs._current["progress"]()
        now["t"] = 500.0  # a step that runs long stays below its end
        late, _ = bonepipe.logs._current["progress"]()
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "assemble: read (step 1/3, 0 % done, time left not yet known)"
    assert lines[1] == "assemble: Booleans (step 2/3, 10 % done, about 90 s left)"
    assert name == "Booleans" and abs(fraction - 0.4) < 1e-9
    assert abs(late - (0.1 + 0.9 * 0.6)) < 1e-9
    try:
        step("cortical")
    except ValueError as error:
        assert "unknown step 'cortical'" in str(error)
    else:
        raise AssertionError("an unknown step was accepted")


def test_the_heartbeat_gives_the_fraction_done_where_the_stage_reports_it(caplog):
    from bonepipe.logs import stage_steps

    with caplog.at_level(logging.INFO, logger="bonepipe"):
        stop = start_heartbeat("clip", every_s=0.05)
        step = stage_steps("clip", {"read": 0.5, "Booleans": 0.5})
        step("read")
        time.sleep(0.1)
        step("Booleans")
        time.sleep(0.3)
        stop.set()
        time.sleep(0.1)
    beats = [r.getMessage() for r in caplog.records if "running for" in r.getMessage()]
    late = [b for b in beats if "(Booleans)" in b]
    assert late, beats
    assert all(
        re.fullmatch(r"clip: \d+ % done \(Booleans\), about \d+ s left; running for \d+ s \(peak memory \d+ MB\)", b)
        for b in late
    ), late


def test_a_step_that_counts_its_own_blocks_reports_the_fraction_from_them(caplog, monkeypatch):
    import bonepipe.logs
    from bonepipe.logs import stage_steps

    now = {"t": 0.0}
    monkeypatch.setattr(bonepipe.logs, "time", SimpleNamespace(time=lambda: now["t"]))
    step = stage_steps("thin", {"shape diameter": 0.5, "extraction": 0.5})
    with caplog.at_level(logging.INFO, logger="bonepipe"):
        step("shape diameter")
        now["t"] = 100.0
        step("extraction")
        now["t"] = 125.0
        step.within(1, 4)  # a quarter of the extraction's blocks in 25 s
    assert bonepipe.logs._current["progress"]() == (0.625, "extraction")
    assert caplog.records[-1].getMessage() == "thin: extraction 1/4 (62 % done, about 75 s left)"
