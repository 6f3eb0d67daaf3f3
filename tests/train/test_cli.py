from flymimic.cli import main
from flymimic.train.runs import list_runs
from tests.cli_errors import assert_one_line_error

from .conftest import TINY


def test_train_prints_progress_and_runs_lists_the_run(tmp_path, capsys):
    overrides = [o for o in TINY if not o.startswith("train.progress")]
    assert (
        main(
            [
                "train",
                "defaults",
                *overrides,
                "--name",
                "osc",
                "--runs",
                str(tmp_path),
                "train.epochs=1",
            ]
        )
        == 0
    )
    out = capsys.readouterr()
    assert "step/s" in out.err or "step]" in out.err or "1/" in out.err  # the tqdm bar
    assert "best epoch 1" in out.out and str(tmp_path / "osc") in out.out
    for f in (
        "config.yaml",
        "metrics.csv",
        "summary.json",
        "checkpoints/best/config.json",
        "checkpoints/last/training_state/state.json",
    ):
        assert (tmp_path / "osc" / f).is_file(), f
    assert (
        main(
            [
                "train",
                "defaults",
                "--name",
                "osc",
                "--runs",
                str(tmp_path),
                "--resume",
                "train.epochs=2",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["runs", "--runs", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert "osc" in table and "cfc" in table
    assert list_runs(tmp_path)[0]["status"] == "finished"


def test_a_bad_config_or_override_is_one_line_and_exit_2(tmp_path, capsys):
    missing = tmp_path / "nowhere.yaml"
    assert main(["train", str(missing)]) == 2
    assert_one_line_error(capsys, "flymimic train", f"{missing}: cannot read")
    assert main(["train", "defaults", "train.lr=fast", "--runs", str(tmp_path)]) == 2
    assert_one_line_error(capsys, "flymimic train", "train.lr")
    assert main(["tune", str(missing)]) == 2
    assert_one_line_error(capsys, "flymimic tune", f"{missing}: cannot read")
    assert not any(tmp_path.iterdir())
