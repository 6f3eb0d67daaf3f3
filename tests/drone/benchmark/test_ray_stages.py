"""The benchmark's trainings, DAgger runs and table cells as Ray tasks (the session's local
Ray): the folders of a local run, landed in the benchmark's folder, with the driver's paths."""

import json
from dataclasses import replace
from functools import partial
from pathlib import Path

import pytest

from flymimic.common.executors import Executor, read_files
from flymimic.drone.benchmark import pipeline as benchmark
from flymimic.drone.benchmark import stages
from flymimic.drone.eval.protocol import ProtocolConfig, balanced_flights, run_flights

PREMOVE = Path(__file__).parents[2] / "fixtures" / "runs" / "drone_premove"  # untrained


def _reproduced(folder):
    """What a rerun of the same jobs reproduces wherever it runs: the weights, and the run
    configurations with the output folder's path replaced. (A checkpoint's training state
    also holds the state of Python's process-wide ``random``, which no training seeds.)"""
    kept = {}
    for name, data in read_files(folder).items():
        if name.endswith("model.safetensors"):
            kept[name] = data
        elif name.endswith("config.yaml"):
            kept[name] = data.decode().replace(str(folder.parent), "OUT")
    return kept


@pytest.mark.slow  # trains and DAgger-s a tiny policy twice: CI runs it after the default suite
def test_a_training_and_its_dagger_as_ray_tasks_give_the_local_pool_s_folders(
    tmp_path, ray_cluster
):
    p = replace(benchmark.PROFILES["tiny"], archs=("cfc",), shared_head=None)
    data = stages.collect_data(
        tmp_path / "data", p.collect_flights, 0, p.labels, time_per_target=8.0
    )
    spec = stages.training_spec(p, data, 0, True, None, None)
    runs = {}
    for kind in ("local", "ray"):
        out = tmp_path / kind
        stages.train_policies(
            p, spec, out / "policies", p.archs, out / "dagger", executor=Executor(kind, 2)
        )
        runs[kind] = out
    for part in ("policies", "dagger"):
        local, ray = (_reproduced(runs[k] / part) for k in ("local", "ray"))
        assert sorted(ray) == sorted(local) and ray == local
        assert any(name.endswith("model.safetensors") for name in ray)
    rounds = [
        json.loads((runs[k] / "dagger" / "cfc" / "summary.json").read_text())["rounds"]
        for k in ("local", "ray")
    ]
    assert [r["outcomes"] for r in rounds[0]] == [r["outcomes"] for r in rounds[1]]
    ray_summary = (runs["ray"] / "dagger" / "cfc" / "summary.json").read_text()
    assert str(runs["ray"] / "policies" / "cfc") in ray_summary  # the driver's paths
    assert "flymimic-job-" not in ray_summary


def test_a_trained_row_s_cell_flown_as_ray_tasks_is_the_local_cell(tmp_path, ray_cluster):
    """The row's checkpoint is sent to the tasks (a Shipped maker), the cell lands in OUT."""
    flights = balanced_flights(2, seed=3)
    short = partial(run_flights, cfg=ProtocolConfig(reach_timeout_s=1.0, hold_s=0.5))
    cells = {}
    for kind, workers in (("local", 1), ("ray", 2)):  # the same flights, however many at once
        out = tmp_path / kind / "premove" / "urban_lawn"
        cells[kind] = stages.table_cell(
            PREMOVE, "urban_lawn", flights, out, workers, fly=short, executor=kind
        )
    assert cells["ray"] == cells["local"] and cells["ray"]["flights"] == 2
    flown = [tmp_path / k / "premove" / "urban_lawn" / "flights" for k in ("local", "ray")]
    assert read_files(flown[1]) == read_files(flown[0]) and len(read_files(flown[1])) == 2
