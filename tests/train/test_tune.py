import subprocess
import sys

import pytest

from flymimic.train.config import dump_yaml, load_config

from .conftest import TINY

SPACE = {
    "model.hparams.units": {"type": "int", "low": 4, "high": 8},
    "model.hparams.backbone_units": {"type": "int", "low": 4, "high": 8},
    "model.hparams.backbone_layers": {"type": "int", "low": 1, "high": 1},
    "train.weight_decay": {"type": "float", "low": 0.0, "high": 0.0},
}


def write_config(path, trials):
    config = load_config(
        None,
        [
            *TINY,
            "name=study",
            f"tune.trials={trials}",
            "tune.warmup_epochs=1",
            "tune.startup_trials=1",
        ],
    )
    config.tune.space = SPACE  # small models, so that a trial takes a fraction of a second
    path.write_text(dump_yaml(config))
    return path


@pytest.mark.slow  # ~10 s: CI runs it after the default suite
def test_two_workers_share_one_sqlite_study_without_losing_or_repeating_trials(tmp_path):
    import optuna
    from optuna.trial import TrialState

    cfg = write_config(tmp_path / "tune.yaml", trials=6)
    cmd = [sys.executable, "-m", "flymimic.cli", "tune", str(cfg), "--runs", str(tmp_path)]
    workers = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outputs = [w.communicate(timeout=240) for w in workers]
    assert all(w.returncode == 0 for w in workers), outputs
    study = optuna.load_study(study_name="study", storage=f"sqlite:///{tmp_path}/study/study.db")
    trials = [t for t in study.get_trials() if not t.user_attrs.get("over_budget")]
    assert sorted(t.number for t in trials) == list(range(6))  # none lost, none repeated
    assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)
    folders = sorted(p.name for p in (tmp_path / "study" / "trials").iterdir())
    assert folders == [f"trial-{i:04d}" for i in range(6)]
    ran = [int(o.split("this worker ran ")[1].split()[0]) for o, _ in outputs]
    assert sum(ran) == 6 and min(ran) >= 1  # both workers took part

    from flymimic.cli import main

    assert main(["tune", str(cfg), "--runs", str(tmp_path), "--report"]) == 0
    assert (tmp_path / "study" / "report" / "history.png").stat().st_size > 1000
    assert (tmp_path / "study" / "report" / "best_trials.txt").read_text().startswith("study study")


def test_the_pruner_follows_the_thesis():
    from flymimic.train.tune import SPACES

    config = load_config()
    assert (config.tune.trials, config.tune.startup_trials, config.tune.warmup_epochs) == (
        40,
        3,
        10,
    )
    assert {"train.lr", "train.lr_decay", "model.hparams.seed"} <= set(SPACES["ncp"])
    assert {
        "model.hparams.backbone_units",
        "model.hparams.forget_bias",
        "train.weight_decay",
    } <= set(SPACES["cfc"])


def test_a_bad_storage_url_is_one_line(tmp_path, capsys):
    from flymimic.cli import main
    from tests.cli_errors import assert_one_line_error

    cfg = write_config(tmp_path / "tune.yaml", trials=1)
    assert (
        main(["tune", str(cfg), "--runs", str(tmp_path), "--storage", "nosuchdb://u:pw@h/x"]) == 2
    )
    err = assert_one_line_error(capsys, "flymimic tune", "--storage / tune.storage: cannot open")
    assert "pw" not in err  # the password is not printed


@pytest.mark.slow  # a worker killed and its trial retried, ~3 s: CI runs it after the default suite
def test_a_trial_whose_worker_died_is_retried_with_its_parameters(tmp_path):
    import time

    import optuna
    from optuna.trial import TrialState

    from flymimic.train.tune import open_study, tune

    config = load_config(None, [*TINY, "name=study", "tune.trials=1", "train.epochs=1"])
    config.tune.space = SPACE
    run_dir = tmp_path / "study"
    run_dir.mkdir()
    study = open_study(config, run_dir, heartbeat=(1, 1))
    dead = study.ask({k: optuna.distributions.IntDistribution(4, 8) for k in list(SPACE)[:2]})
    study._storage.record_heartbeat(dead._trial_id)  # then its worker is killed: no more beats
    time.sleep(2.5)  # well past the grace period (1 s)
    assert tune(config, run_dir, heartbeat=(1, 1)) == 1
    trials = study.get_trials()
    assert trials[0].state == TrialState.FAIL
    retry = trials[1]
    assert retry.state == TrialState.COMPLETE and retry.system_attrs["failed_trial"] == 0
    assert {k: retry.params[k] for k in dead.params} == dead.params


def test_a_journal_storage_round_trips_a_study(tmp_path):
    import optuna
    from optuna.trial import TrialState

    from flymimic.train.tune import open_study, report, tune

    config = load_config(None, [*TINY, "name=study", "tune.trials=2", "train.epochs=1"])
    config.tune.space = SPACE
    url = f"journal:///{tmp_path / 'study.log'}"
    assert tune(config, tmp_path / "study", storage=url) == 2
    assert not (tmp_path / "study" / "study.db").exists()  # the journal, not the default SQLite
    reopened = open_study(config, tmp_path / "study", url, create=False)
    assert [t.state for t in reopened.get_trials()[:2]] == [TrialState.COMPLETE] * 2
    plain = optuna.load_study(
        study_name="study",
        storage=optuna.storages.JournalStorage(
            optuna.storages.journal.JournalFileBackend(str(tmp_path / "study.log"))
        ),
    )
    assert plain.best_value == reopened.best_value  # Optuna's own reader sees the same study
    import matplotlib

    style = dict(matplotlib.rcParams)
    assert report(config, tmp_path / "study", url).startswith("study study: 2 complete")
    assert (tmp_path / "study" / "report" / "history.png").is_file()
    assert dict(matplotlib.rcParams) == style  # Optuna's ggplot style did not leak out


def test_a_journal_in_a_missing_folder_is_one_line(tmp_path, capsys):
    from flymimic.cli import main
    from tests.cli_errors import assert_one_line_error

    cfg = write_config(tmp_path / "tune.yaml", trials=1)
    url = f"journal:///{tmp_path / 'nowhere' / 'study.log'}"
    assert main(["tune", str(cfg), "--runs", str(tmp_path), "--storage", url]) == 2
    assert_one_line_error(capsys, "flymimic tune", "expected journal:///PATH")


@pytest.mark.slow  # ~20 s on a loaded 2-core machine: CI runs it after the default suite
def test_tune_on_ray_runs_the_trials_as_tasks_and_brings_their_folders_back(
    ray_cluster, tmp_path, capsys
):
    from optuna.trial import TrialState

    from flymimic.cli import main
    from flymimic.train.tune import open_study

    cfg = write_config(tmp_path / "tune.yaml", trials=2)
    args = ["tune", str(cfg), "--runs", str(tmp_path), "--executor", "ray", "--workers", "2"]
    assert main(args) == 0
    assert "Ray ran 2 trial(s)" in capsys.readouterr().out
    config = load_config(str(cfg))
    study = open_study(config, tmp_path / "study", create=False)
    trials = [t for t in study.get_trials() if not t.user_attrs.get("over_budget")]
    assert [t.number for t in trials] == [0, 1]
    assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)
    assert all(t.intermediate_values for t in trials)  # the tasks' epochs reached the study
    for t in trials:  # each trial's run folder, written on a worker, is here
        folder = tmp_path / "study" / "trials" / f"trial-{t.number:04d}"
        assert (folder / "config.yaml").is_file() and (folder / "metrics.csv").is_file()
        assert f"trial-{t.number:04d}" in (folder / "config.yaml").read_text()


@pytest.mark.slow  # Ray workers start torch: CI runs it after the default suite
def test_a_trial_failing_on_ray_is_one_line_and_leaves_no_trial_running(
    ray_cluster, tmp_path, capsys
):
    from optuna.trial import TrialState

    from flymimic.cli import main
    from flymimic.train.tune import open_study
    from tests.cli_errors import assert_one_line_error

    cfg = write_config(tmp_path / "tune.yaml", trials=3)
    config = load_config(str(cfg))
    config.tune.space = {**SPACE, "train.lr": {"type": "float", "low": -1.0, "high": -1.0}}
    cfg.write_text(dump_yaml(config))  # lr -1: every trial fails on its worker
    args = ["tune", str(cfg), "--runs", str(tmp_path), "--executor", "ray", "--workers", "2"]
    assert main(args) == 1
    assert_one_line_error(capsys, "flymimic tune", "failed on its Ray worker: .*train.lr")
    study = open_study(config, tmp_path / "study", create=False)
    states = [t.state for t in study.get_trials()]
    assert TrialState.FAIL in states and TrialState.RUNNING not in states
    # a trial ended by the failure (if one was still running) is queued again
    waiting = [t for t in study.get_trials() if t.state == TrialState.WAITING]
    assert all("failed_trial" in t.system_attrs for t in waiting)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--executor", "ray", "--ray-address", "nohost"], "--ray-address: expected auto"),
        (["--ray-address", "auto"], "--ray-address needs --executor ray"),
    ],
)
def test_a_bad_executor_is_one_line(tmp_path, capsys, flags, message):
    from flymimic.cli import main
    from tests.cli_errors import assert_one_line_error

    cfg = write_config(tmp_path / "tune.yaml", trials=1)
    assert main(["tune", str(cfg), "--runs", str(tmp_path), *flags]) == 2
    assert_one_line_error(capsys, "flymimic tune", message)
    assert not (tmp_path / "study").exists()


def test_an_unknown_executor_is_one_line(tmp_path, capsys):
    from flymimic.cli import main
    from tests.cli_errors import assert_one_line_error

    cfg = write_config(tmp_path / "tune.yaml", trials=1)
    with pytest.raises(SystemExit) as exit:
        main(["tune", str(cfg), "--runs", str(tmp_path), "--executor", "dask"])
    assert exit.value.code == 2
    assert_one_line_error(capsys, "flymimic tune", "--executor: invalid choice: 'dask'")


def test_ray_missing_is_one_line_naming_the_extra(tmp_path, capsys, monkeypatch):
    from flymimic.cli import main
    from tests.cli_errors import assert_one_line_error

    monkeypatch.setitem(sys.modules, "ray", None)
    cfg = write_config(tmp_path / "tune.yaml", trials=1)
    assert main(["tune", str(cfg), "--runs", str(tmp_path), "--executor", "ray"]) == 2
    assert_one_line_error(capsys, "flymimic tune", r"pip install 'flymimic\[cluster\]'")
