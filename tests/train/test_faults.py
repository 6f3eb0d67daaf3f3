"""`flymimic train` killed at a random point (SIGKILL, SIGINT) resumes to the same weights as
a run never interrupted; of two started together into one folder, one is refused."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest
import torch
from safetensors.torch import load_file

from flymimic.train.config import load_config
from flymimic.train.trainer import train

from .conftest import TINY

RUN = [*TINY, "train.epochs=30"]
CLI = "import sys; from flymimic.cli import main; sys.exit(main(sys.argv[1:]))"


def default_sigint() -> None:
    """In the child before it starts: SIGINT to its default (a test run in the background of
    a non-interactive shell ignores SIGINT, and a child would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(runs, name, *extra):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    args = [sys.executable, "-c", CLI, "train", "defaults", *RUN, *extra]
    return subprocess.Popen(
        [*args, "--runs", str(runs), "--name", name],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=default_sigint,
    )


def kill_after_first_checkpoint(process, run, sig, seed):
    """Wait for the first checkpoint, then a random moment more, then send ``sig``."""
    deadline = time.monotonic() + 120
    while not (run / "summary.json").exists() and process.poll() is None:
        assert time.monotonic() < deadline, "the run never wrote its first checkpoint"
        time.sleep(0.02)
    time.sleep(random.Random(seed).uniform(0.0, 0.8))
    process.send_signal(sig)
    return process.communicate(timeout=120)


def weights(run):
    return load_file(str(run / "checkpoints" / "last" / "model.safetensors"))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_a_killed_run_resumes_to_the_weights_of_an_uninterrupted_one(tmp_path, sig):
    run = tmp_path / "killed"
    _, err = kill_after_first_checkpoint(start(tmp_path, "killed"), run, sig, seed=int(sig))
    status = json.loads((run / "summary.json").read_text())["status"]
    if sig == signal.SIGINT:
        assert status == "interrupted", err
        assert err.strip().endswith("interrupted; what finished is kept"), err
    before = json.loads((run / "summary.json").read_text())["step"]
    config = load_config(None, [*RUN, "name=killed"])
    resumed = train(config, run, resume=True)
    assert resumed.status == "finished" and resumed.step >= before
    straight = train(config, tmp_path / "straight")
    figures = ("epoch", "step", "train_loss", "val_loss")
    assert [[r[k] for k in figures] for r in resumed.history] == [
        [r[k] for k in figures] for r in straight.history
    ]  # nothing that finished before the kill was lost or changed
    a, b = weights(run), weights(tmp_path / "straight")
    assert all(torch.equal(a[k], b[k]) for k in b)


@pytest.mark.slow
def test_of_two_runs_started_together_in_one_folder_one_is_refused(tmp_path):
    both = [start(tmp_path, "twin", "train.epochs=2") for _ in range(2)]
    outputs = [p.communicate(timeout=240) for p in both]
    codes = sorted(p.returncode for p in both)
    assert codes == [0, 2], outputs
    (refused,) = [err for p, (_, err) in zip(both, outputs, strict=True) if p.returncode == 2]
    assert "holds run.lock" in refused or "holds a run already" in refused
    assert json.loads((tmp_path / "twin" / "summary.json").read_text())["status"] == "finished"
