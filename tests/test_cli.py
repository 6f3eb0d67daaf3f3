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
    with pytest.raises(SystemExit):
        main(["fly-to-the-moon"])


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
