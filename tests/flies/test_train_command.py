"""``flymimic flies train``: the benchmark's recipes on a user's dataset, overridable, resumable,
and a policy the evaluation loads."""

from __future__ import annotations

import json

import pytest
import yaml

from flymimic.cli import main
from flymimic.flies.data.dataset import read_meta
from flymimic.flies.policies.loading import load_actor
from flymimic.flies.reference.simulate import simulate
from tests.cli_errors import assert_one_line_error


def _run(*argv: str) -> int:
    return main(["flies", *argv])


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from flymimic.flies.data.dataset import sequences_from_recording, write_dataset

    rec = simulate(6, 130, seed=1)
    path = tmp_path_factory.mktemp("flies") / "d.h5"
    write_dataset(path, sequences_from_recording(rec), rec.meta, window=60, seed=0)
    return path


def test_a_recipe_trains_on_the_files_windows_with_the_overrides_given(data, tmp_path, capsys):
    run = tmp_path / "srnn"
    flags = ("--model", "srnn", "--profile", "tiny", "--train.steps", "3", "--train.lr", "0.004")
    assert _run("train", "--data", str(data), "--out", str(run), *flags) == 0
    assert "srnn (tiny) step_budget after 3 steps" in capsys.readouterr().out
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["model"]["name"] == "srnn" and config["name"] == "srnn"
    assert config["train"]["lr"] == 0.004 and config["train"]["steps"] == 3
    assert config["data"]["options"]["path"] == str(data)
    assert config["data"]["window"] == 60  # the file's windows, whole
    assert load_actor(str(run), read_meta(data)).name == "srnn"
    # resumed with a larger budget: the same run goes on from its checkpoint
    assert (
        _run("train", "--data", str(data), "--out", str(run), "--resume", "--train.steps", "5") == 0
    )
    assert "srnn step_budget after 5 steps" in capsys.readouterr().out


def test_print_config_shows_the_recipe_and_trains_nothing(data, tmp_path, capsys):
    run = tmp_path / "v"
    argv = ("train", "--data", str(data), "--out", str(run), "--profile", "tiny", "--print-config")
    assert _run(*argv) == 0
    config = json.loads(capsys.readouterr().out)
    assert config["model"]["name"] == "vrnn" and config["model"]["hparams"]["latent"] == "mixed"
    assert config["objective"]["name"] == "rws_smc" and not run.exists()


def test_bad_input_is_one_line(data, tmp_path, capsys):
    out = str(tmp_path / "r")
    assert _run("train", "--data", str(tmp_path / "nope.h5"), "--out", out) == 2
    assert_one_line_error(capsys, "flymimic flies train", "--data")
    not_h5 = tmp_path / "x.h5"
    not_h5.write_text("hello")
    assert _run("train", "--data", str(not_h5), "--out", out) == 2
    assert_one_line_error(capsys, "flymimic flies train", f"{not_h5}: not a readable HDF5 file")
    with pytest.raises(SystemExit) as stop:
        _run("train", "--data", str(data), "--out", out, "--model", "gpt")
    assert stop.value.code == 2
    assert_one_line_error(capsys, "flymimic flies train", "invalid choice: 'gpt'")
    assert _run("train", "--data", str(data), "--out", out, "--resume") == 2
    assert_one_line_error(capsys, "flymimic flies train", "--resume:")
