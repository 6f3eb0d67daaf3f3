from __future__ import annotations

import subprocess
import sys

import pytest

from flymimic.common.progress import QUIET_VARIABLE, bar_disabled, stage_line, stage_text


def test_a_stage_line_names_the_seconds_since_the_start(capsys):
    stage_line(0.0)("training cfc")
    out = capsys.readouterr().out
    assert out.endswith("s] training cfc\n") and out.startswith("[")
    assert stage_text(1e18, "x").startswith("[") and "-" in stage_text(1e18, "x")


def test_quiet_silences_stage_lines_and_bars(monkeypatch, capsys):
    monkeypatch.setenv(QUIET_VARIABLE, "1")
    stage_line(0.0)("training cfc")
    assert capsys.readouterr().out == ""
    assert bar_disabled(True)
    monkeypatch.setenv(QUIET_VARIABLE, "0")
    assert not bar_disabled(True) and bar_disabled(False)


def _simulate(tmp_path, *before: str) -> subprocess.CompletedProcess:
    out = tmp_path / f"flies{len(before)}.h5"
    command = [sys.executable, "-m", "flymimic", *before, "flies", "simulate"]
    args = ["--arenas", "1", "--steps", "5", "--window", "5", "--seed", "0", "--out", str(out)]
    return subprocess.run(command + args, capture_output=True, text=True, timeout=120)


@pytest.mark.slow  # two CLI processes, ~6 s: CI runs it after the default suite
def test_flymimic_quiet_prints_the_result_without_the_progress_bar(tmp_path):
    loud, quiet = _simulate(tmp_path), _simulate(tmp_path, "--quiet")
    assert loud.returncode == quiet.returncode == 0, loud.stderr + quiet.stderr
    assert "simulate:" in loud.stderr and "100%" in loud.stderr
    assert quiet.stderr == ""
    assert '"windows"' in quiet.stdout and quiet.stdout == loud.stdout.replace("flies0", "flies1")


def test_the_countdown_extrapolates_the_pace_so_far(monkeypatch):
    import flymimic.common.progress as progress

    monkeypatch.setattr(progress.time, "time", lambda: 100.0)
    assert progress.countdown_text(2, 8, 40.0) == "2 of 8 done, about 180 s left"
    assert progress.countdown_text(8, 8, 40.0) == "8 of 8 done"
    assert progress.countdown_text(0, 8, 40.0, "trained") == "0 of 8 trained"
