"""--device on drone select and drone benchmark: refused where CUDA is absent, before anything
runs; the benchmark's trainings get it as train.device, and the CPU default changes nothing."""

from __future__ import annotations

import pytest
import torch

from flymimic.cli import main
from flymimic.drone.benchmark.profiles import PROFILES
from flymimic.drone.cli import BenchmarkOptions, benchmark_profile
from tests.cli_errors import assert_one_line_error

NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="tells what happens without CUDA")


@NO_CUDA
@pytest.mark.parametrize(
    "argv",
    [
        ["select", "--policy", "p", "--env", "urban_patio", "--device", "cuda"],
        ["benchmark", "--profile", "tiny", "--device", "cuda:1"],
    ],
    ids=["select", "benchmark"],
)
def test_cuda_without_cuda_is_one_line_and_nothing_runs(argv, tmp_path, capsys):
    assert main(["drone", *argv, "--out", str(tmp_path / "out")]) == 2
    assert_one_line_error(capsys, f"flymimic drone {argv[0]}", "cuda.* requested but")
    assert not (tmp_path / "out").exists()


def test_the_benchmark_device_is_its_trainings_train_device(tmp_path):
    cpu = benchmark_profile(BenchmarkOptions(out=tmp_path, profile="tiny"))
    assert cpu.train_overrides == PROFILES["tiny"].train_overrides  # the default: unchanged
    auto = benchmark_profile(BenchmarkOptions(out=tmp_path, profile="tiny", device="auto"))
    assert auto.train_overrides == [*PROFILES["tiny"].train_overrides, "train.device=auto"]
