import json

import pytest

from flymimic.cli import main
from flymimic.demo import oscillator_batch, run_demo
from flymimic.nn.summary import TABLE_4_2, parameter_table


def test_models_table_matches_the_thesis_where_the_layouts_agree():
    rows = {r["model"]: r for r in parameter_table()}
    # NCP, Sparse-CfC, CT-RNN, GRU-ODE and CfC follow the thesis's layouts exactly
    for name in ("ncp", "sparse_cfc", "ctrnn", "gruode", "cfc"):
        assert round(rows[name]["without_readout"], -2) == TABLE_4_2[name], name
    assert rows["ncp"]["total"] == 22_398


def test_models_command_prints_every_model(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for name in ("ltc", "ncp", "cfc", "sparse_cfc", "lstm", "tcn", "22.4k"):
        assert name in out


def test_demo_trains_and_writes_results(tmp_path):
    rows = run_demo(["cfc", "lstm"], steps=30, batch=8, length=16, seed=0, out=tmp_path)
    summary = json.loads((tmp_path / "results.json").read_text())
    assert [r["model"] for r in summary["rows"]] == ["cfc", "lstm"]
    for r in rows:
        assert r["last_train_mse"] < r["first_train_mse"]  # training reduces the loss


def test_oscillator_task_is_reproducible_and_irregular():
    import torch

    a = oscillator_batch(4, 10, torch.Generator().manual_seed(1))
    b = oscillator_batch(4, 10, torch.Generator().manual_seed(1))
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert a[1].std() > 0.05  # the clock is irregular


def test_unknown_command_gets_help(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["fly-to-the-moon"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flymimic: error: argument COMMAND")
    assert "'fly-to-the-moon'" in err and "drone" in err  # what was found, what is allowed


def _flymimic(*argv):
    """``python -m flymimic.cli ARGV`` in a fresh process."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = dict(os.environ)
    src = str(Path(__file__).parents[1] / "src")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (src, env.get("PYTHONPATH")) if p)
    return subprocess.run(
        [sys.executable, "-m", "flymimic.cli", *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def test_a_bad_flag_value_is_one_line_on_stderr_naming_the_full_command():
    done = _flymimic("drone", "fly", "--policy", "expert", "--flights", "many")
    assert done.returncode == 2 and done.stdout == ""
    assert "Traceback" not in done.stderr and done.stderr.count("\n") == 1
    assert done.stderr.startswith(
        "flymimic drone fly: error: --flights: expected an integer, got 'many'"
    )


@pytest.mark.slow  # a CLI subprocess, ~2.5 s: CI runs it after the default suite
def test_a_bad_value_found_by_the_command_itself_is_one_line_on_stderr(tmp_path):
    out = tmp_path / "flies.h5"
    out.write_text("a user's")
    argv = ["flies", "simulate", "--arenas", "1", "--steps", "2", "--seed", "0", "--out", str(out)]
    done = _flymimic(*argv)
    assert done.returncode == 2 and done.stdout == ""
    assert "Traceback" not in done.stderr and done.stderr.count("\n") == 1
    assert done.stderr.startswith(f"flymimic flies simulate: error: {out} exists; choose another")
    assert out.read_text() == "a user's"
    bad = _flymimic(
        "flies", "simulate", "--arenas", "x", "--steps", "2", "--seed", "0", "--out", out
    )
    assert bad.returncode == 2 and bad.stdout == "" and bad.stderr.count("\n") == 1
    assert bad.stderr.startswith(
        "flymimic flies simulate: error: --arenas: expected an integer, got 'x'"
    )


def test_nested_subcommands_parse_with_one_line_errors_and_know_their_name():
    from flymimic.cli import build_parser
    from flymimic.common.cli import Parser

    args = build_parser("drone").parse_args(["drone", "fly", "--policy", "expert"])
    assert args.prog == "flymimic drone fly"
    drone = build_parser("drone")._subparsers._group_actions[0].choices["drone"]
    assert all(isinstance(p, Parser) for p in drone._subparsers._group_actions[0].choices.values())


def test_a_command_s_refusal_is_exit_2_and_one_line(tmp_path, capsys):
    assert main(["flies", "benchmark", "--out", str(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert err.startswith(f"flymimic flies benchmark: error: {tmp_path} exists")


def test_help_answers_without_importing_torch():
    import subprocess
    import sys

    code = (
        "import sys; from flymimic.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "demo" in out.stdout and out.stdout.strip().endswith("False")


@pytest.mark.parametrize("name", ["demo", "models", "train", "tune", "runs"])
def test_the_help_line_is_the_subcommand_s_own(name):
    from flymimic.cli import SUBCOMMANDS, build_parser

    sub = next(a for a in build_parser(name)._actions if a.dest == "command")
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert helps[name] == SUBCOMMANDS[name][1]
