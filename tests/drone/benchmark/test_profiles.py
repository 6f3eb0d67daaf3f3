"""The quick profile's one learning rate, and the per-architecture rates without it."""

import argparse
from dataclasses import replace

from flymimic.common.flags import read_command
from flymimic.drone.benchmark import stages
from flymimic.drone.benchmark.profiles import PROFILES
from flymimic.drone.cli import benchmark_profile, register
from flymimic.drone.learn.training import TABLE_4_1, phase_config
from flymimic.train.config import parse_overrides


def _train_section(profile, arch, tmp_path):
    """The run config's train section of ``arch`` as the benchmark's ``profile`` trains it."""
    spec = stages.training_spec(profile, tmp_path, 0, True, None, None)
    pairs = parse_overrides(list(spec.overrides))
    return phase_config(arch, spec.profile, "run", 0, {}, 1, 1, pairs, False).train


def test_quick_trains_every_core_at_one_rate_and_without_the_override_at_table_4_1s(tmp_path):
    quick = PROFILES["quick"]
    assert "train.lr=2e-3" in quick.train_overrides
    for arch in ("ncp", "cfc", "lstm"):
        t = _train_section(quick, arch, tmp_path)
        assert (t.lr, t.lr_decay) == (2e-3, TABLE_4_1[arch]["lr_decay"])
    own = [o for o in quick.train_overrides if not o.startswith("train.lr=")]
    for arch in ("ncp", "cfc", "lstm"):
        t = _train_section(replace(quick, train_overrides=own), arch, tmp_path)
        assert (t.lr, t.lr_decay) == (TABLE_4_1[arch]["lr"], TABLE_4_1[arch]["lr_decay"])


def test_the_quick_profile_at_table_4_1s_rates_from_the_command_line(tmp_path):
    # --train-overrides replaces the profile's list: the same list without train.lr
    argv = ["drone", "benchmark", "--profile", "quick", "--train-overrides", "data.window=32"]
    argv += ["data.batch_size=8", "train.steps=240"]
    parser = argparse.ArgumentParser(prog="flymimic")
    register(parser.add_subparsers(dest="command"))
    profile = benchmark_profile(*read_command(parser.parse_args(argv)))
    assert profile.train_overrides == ["data.window=32", "data.batch_size=8", "train.steps=240"]
    assert _train_section(profile, "gruode", tmp_path).lr == TABLE_4_1["gruode"]["lr"]
