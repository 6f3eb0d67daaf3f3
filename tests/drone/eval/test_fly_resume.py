"""Flights are kept on disk as each ends, and a rerun into the same folder flies only the rest."""

from __future__ import annotations

import inspect
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flymimic.drone.eval.cells import Hover
from flymimic.drone.eval.protocol import (
    ProtocolConfig,
    balanced_flights,
    flight_file,
    run_flights,
    summarise,
    write_results,
)
from flymimic.drone.world.drone_world import WorldConfig

SRC = Path(__file__).parents[3] / "src"
SHORT = ProtocolConfig(reach_timeout_s=1.0, hold_s=0.5)  # a hover flight times out in ~1 s
TINY = WorldConfig(renderer="tiny")
KEY = {"candidate": "hover", "scene": "urban_lawn", "renderer": "tiny"}


class CountingHover(Hover):
    """Hover, counting the flights it made a policy for."""

    def __init__(self) -> None:
        self.seeds: list[int] = []

    def __call__(self, seed: int):  # noqa: ANN204
        self.seeds.append(seed)
        return super().__call__(seed)


def _fly(out, factory, flights, key=KEY, cfg=SHORT):
    return run_flights("urban_lawn", factory, flights, cfg, TINY, out_dir=out, key=key)


def test_a_rerun_reads_back_the_kept_flights_and_flies_only_the_missing(tmp_path):
    flights = balanced_flights(3, seed=5)
    first = CountingHover()
    results = _fly(tmp_path, first, flights)
    assert first.seeds == [5, 6, 7]
    assert all(flight_file(tmp_path, f).is_file() for f in flights)
    flight_file(tmp_path, flights[1]).unlink()  # as if cut off before the second one ended
    again = CountingHover()
    rerun = _fly(tmp_path, again, flights)
    assert again.seeds == [6]
    assert [r.seed for r in rerun] == [5, 6, 7]
    assert [r.path for r in rerun] == [r.path for r in results]  # the same flights


@pytest.mark.slow
def test_flights_kept_for_another_policy_or_protocol_are_flown_again(tmp_path):
    flights = balanced_flights(2)
    _fly(tmp_path, CountingHover(), flights)
    other_policy, other_protocol = CountingHover(), CountingHover()
    _fly(tmp_path, other_policy, flights[:1], key={**KEY, "candidate": "runs/other"})
    _fly(tmp_path, other_protocol, flights[1:], cfg=ProtocolConfig(reach_timeout_s=0.5))
    assert other_policy.seeds == [0] and other_protocol.seeds == [1]


def test_write_results_keeps_what_the_flights_were_flown_with(tmp_path):
    flights = balanced_flights(2)
    results = _fly(tmp_path, CountingHover(), flights)
    write_results(tmp_path, results, summarise(results, "urban_lawn", "hover"))
    again = CountingHover()
    _fly(tmp_path, again, flights)
    assert again.seeds == []
    assert json.loads((tmp_path / "summary.json").read_text())["flights"] == 2


# -- a flying process interrupted --------------------------------------------------------------

DRIVER = """
import sys
from flymimic.drone.eval.cells import Hover, cell_key
from flymimic.drone.eval.protocol import (ProtocolConfig, balanced_flights, run_flights,
    summarise, write_results)
from flymimic.drone.world.drone_world import WorldConfig

class Counting(Hover):
    flown = 0
    def __call__(self, seed):
        Counting.flown += 1
        return super().__call__(seed)

out = sys.argv[1]
try:
    results = run_flights("urban_lawn", Counting(), balanced_flights(5, 3),
                          ProtocolConfig(reach_timeout_s=3.0, hold_s=0.5),
                          WorldConfig(renderer="tiny"), out_dir=out,
                          key=cell_key("hover", "urban_lawn", "tiny"))
except KeyboardInterrupt:
    sys.exit(130)
write_results(out, results, summarise(results, "urban_lawn", "hover"))
print("flown", Counting.flown)
"""


def default_sigint() -> None:
    """In the child before it starts: SIGINT to its default. A test run started in the
    background of a non-interactive shell (``cmd &``) ignores SIGINT, and a child inherits
    that, so the interrupt the test sends would never arrive."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli_passes_out_dir() -> bool:
    from flymimic.drone.cli import run_fly

    return "out_dir=" in inspect.getsource(run_fly)


def _command(how: str, out: Path) -> list[str]:
    if how == "library":
        return [sys.executable, "-c", DRIVER, str(out)]
    main = "import sys; from flymimic.cli import main; sys.exit(main(sys.argv[1:]))"
    fly = ["drone", "fly", "--env", "urban_lawn", "--policy", "hover", "--renderer", "tiny"]
    on_ray = ["--executor", "ray"] if how == "cli-ray" else []  # a Ray started by the command
    return [sys.executable, "-c", main, *fly, "--flights", "3", "--out", str(out), *on_ray]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["library", "cli", "cli-ray"])
def test_interrupted_flying_keeps_finished_flights_and_the_rerun_completes(tmp_path, how):
    if how == "cli-ray":
        pytest.importorskip("ray")
    if how.startswith("cli") and not _cli_passes_out_dir():
        pytest.skip("drone fly does not pass --out to run_flights (out_dir=, key=) yet")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    out = tmp_path / "fly"
    proc = subprocess.Popen(
        _command(how, out),
        env=env,
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    deadline = time.monotonic() + 240
    while not list((out / "flights").glob("flight_*.json")) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130
    kept = {p.name: p.read_bytes() for p in (out / "flights").glob("flight_*.json")}
    n = 5 if how == "library" else 3
    assert 1 <= len(kept) < n
    rerun = subprocess.run(_command(how, out), env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr
    if how == "library":
        assert f"flown {n - len(kept)}" in rerun.stdout
    assert all((out / "flights" / name).read_bytes() == data for name, data in kept.items())
    assert json.loads((out / "summary.json").read_text())["flights"] == n


def test_a_cell_is_keyed_by_the_rules_and_a_scripted_pilot_by_its_code(monkeypatch):
    import dataclasses

    import flymimic.drone.eval.cells as cells

    key = cells.cell_key("threshold", "urban_lawn", "tiny")
    assert key["checkpoint_digest"].startswith("threshold-") and key["rules_digest"]
    assert cells.cell_key("threshold", "urban_lawn", "tiny") == key  # stable
    softer = dataclasses.make_dataclass("P", [("solid_obstacles", bool, False)])
    monkeypatch.setattr(cells, "ProtocolConfig", softer)
    assert cells.cell_key("threshold", "urban_lawn", "tiny")["rules_digest"] != key["rules_digest"]


def test_an_exported_policy_flown_at_another_serve_rate_is_flown_again(tmp_path):
    import flymimic.drone.eval.cells as cells

    policy = tmp_path / "policy.onnx"
    policy.write_bytes(b"not read for its graph here")
    at_10 = cells.fly_key([policy], "urban_lawn", "tiny", serve_rate=10.0)
    assert at_10["serve_rate"] == 10.0
    assert cells.fly_key([policy], "urban_lawn", "tiny", serve_rate=10) == at_10
    assert cells.fly_key([policy], "urban_lawn", "tiny", serve_rate=20.0) != at_10
    # a checkpoint folder or a scripted pilot does not fly through the runner
    assert "serve_rate" not in cells.fly_key(["threshold"], "urban_lawn", "tiny", serve_rate=20.0)
