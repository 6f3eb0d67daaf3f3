"""``flymimic tune CONFIG``: TPE hyperparameter search with Optuna ("Hyperparameter Tuning").

The thesis: a TPE sampler, a median pruner that prunes nothing in the first 3 trials and
checks from the 10th epoch, and the objective "lowest train+validation loss" of a trial, over
40 trials per model. Search spaces per model cover the parameters of Table 4.1 (learning rate,
decay, units, backbone units/layers, dropout, forget bias, weight decay, NCP connection seed);
``tune.space`` in the config replaces or adds entries, keyed by the dotted config key:

    tune:
      space:
        model.hparams.units: {type: int, low: 8, high: 32}
        train.lr: {type: float, low: 1.0e-4, high: 1.0e-2, log: true}

Storage is a SQLite file ``runs/<name>/study.db`` unless ``tune.storage``/``--storage`` gives
an Optuna RDB URL (``postgresql://user@host/db`` for many machines) or ``journal:///PATH``, an
Optuna journal file (for machines that share a filesystem but no database server; it keeps no
heartbeats, so a killed worker's trial stays RUNNING instead of being retried): every worker
started on the same study shares its trials. Trial numbers are handed out by the storage, so
workers never repeat one; a worker stops when the study has ``tune.trials`` trials numbered
below that budget (a trial asked for beyond it is marked FAIL with user attribute
``over_budget`` and never trained).
Each trial is a run folder ``runs/<name>/trials/trial-NNNN/``.

``--executor ray`` (:func:`tune_on_ray`): this process holds the study and asks it for each
trial's parameters; each trial trains as a Ray task (on any node, with no access to the
storage) and its run folder comes back here. The task prunes against the study's complete
trials as they were when it was asked (the median pruner looks at complete trials only), and
its per-epoch figures are reported to the study when it ends. A dataset file named by
``data.options.path`` is sent to the tasks; other data must be at the same path on every node.

``--report`` prints the best trials and writes ``report/history.png`` and
``report/importance.png``.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from flymimic.common.cli import CommandFailed, UsageError
from flymimic.common.files import atomic_write_text
from flymimic.train.config import (
    ConfigError,
    RunConfig,
    apply_overrides,
    from_dict,
    to_dict,
)
from flymimic.train.trainer import mark_status, train

LR = {"type": "float", "low": 1e-4, "high": 1e-2, "log": True}
DECAY = {"type": "float", "low": 0.8, "high": 1.0}
UNITS = {"type": "int", "low": 32, "high": 256}
SEED = {"type": "int", "low": 0, "high": 2**15}
DROPOUT = {"type": "float", "low": 0.0, "high": 0.3}
COMMON = {"train.lr": LR, "train.lr_decay": DECAY}
# what was tuned for each model in Table 4.1 (the rest was fixed ahead of time)
SPACES: dict[str, dict[str, dict[str, Any]]] = {
    "ncp": {**COMMON, "model.hparams.seed": SEED},
    "sparse_cfc": {**COMMON},  # wiring and seed fixed to the NCP's (Table 4.1 (c))
    "cfc": {
        **COMMON,
        "model.hparams.units": UNITS,
        "model.hparams.backbone_units": {"type": "int", "low": 32, "high": 256},
        "model.hparams.backbone_layers": {"type": "int", "low": 1, "high": 3},
        "model.hparams.forget_bias": {"type": "float", "low": 0.5, "high": 5.0},
        "train.weight_decay": {"type": "float", "low": 1e-9, "high": 1e-4, "log": True},
    },
    "ctrnn": {**COMMON, "model.hparams.units": UNITS},
    "gruode": {**COMMON, "model.hparams.units": UNITS},
    "ltc": {**COMMON, "model.hparams.units": {"type": "int", "low": 16, "high": 128}},
    "lstm": {**COMMON, "model.hparams.units": UNITS, "model.hparams.dropout": DROPOUT},
    "gru": {**COMMON, "model.hparams.units": UNITS},
    "tcn": {**COMMON, "model.hparams.filters": UNITS, "model.hparams.dropout": DROPOUT},
}


def search_space(config: RunConfig) -> dict[str, dict[str, Any]]:
    space = dict(SPACES.get(config.model.name, COMMON))
    space.update(config.tune.space)
    for key, spec in space.items():
        kind = spec.get("type")
        if kind == "categorical":
            if not spec.get("choices"):
                raise ConfigError(f"tune.space.{key}: categorical needs a non-empty 'choices'")
        elif kind in ("int", "float"):
            if not {"low", "high"} <= set(spec):
                raise ConfigError(f"tune.space.{key}: needs 'low' and 'high'")
        else:
            raise ConfigError(
                f"tune.space.{key}.type: expected one of int, float, categorical; got {kind!r}"
            )
    return space


def suggest(trial, space: dict[str, dict[str, Any]]) -> list[tuple[str, Any]]:
    values = []
    for key, spec in space.items():
        if spec["type"] == "int":
            v = trial.suggest_int(
                key, int(spec["low"]), int(spec["high"]), log=spec.get("log", False)
            )
        elif spec["type"] == "float":
            v = trial.suggest_float(
                key, float(spec["low"]), float(spec["high"]), log=spec.get("log", False)
            )
        else:
            v = trial.suggest_categorical(key, spec["choices"])
        values.append((key, v))
    return values


HEARTBEAT_S = 60
"""Seconds between a running trial's heartbeats in the storage."""
GRACE_S = 300
"""A RUNNING trial whose last heartbeat is older than this is failed and retried (its worker
was killed); the heartbeat comes from its own thread, so a slow epoch does not delay it."""


def _retry_callback(optuna):
    """Optuna's re-queue of a failed stale trial (``RetryHeartbeatStaleTrialCallback`` since
    4.9, ``RetryFailedTrialCallback`` before), up to 3 times per trial."""
    storages = optuna.storages
    retry = getattr(storages, "RetryHeartbeatStaleTrialCallback", None)
    return (retry or storages.RetryFailedTrialCallback)(max_retry=3)


def _callback_argument(optuna) -> str:
    import inspect

    names = inspect.signature(optuna.storages.RDBStorage.__init__).parameters
    if "heartbeat_stale_trial_callback" in names:
        return "heartbeat_stale_trial_callback"
    return "failed_trial_callback"


def _storage_error(url: str, error: Exception) -> UsageError:
    try:
        from sqlalchemy.engine import make_url

        shown = make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - an unparseable URL is shown as given
        shown = url
    reason = " ".join(str(error).split())[:200]
    return UsageError(
        f"--storage / tune.storage: cannot open the Optuna storage {shown!r} "
        f"({type(error).__name__}: {reason}); expected an RDB URL such as "
        "sqlite:///study.db or postgresql://user@host/db"
    )


def _open_storage(
    optuna,
    url: str,
    engine_kwargs: dict,
    attempts: int = 5,
    heartbeat: tuple[int, int] = (HEARTBEAT_S, GRACE_S),
):
    """RDBStorage(url) with heartbeats (``heartbeat``: interval and grace period, seconds) and
    the retry of stale trials, itself retried: workers started together race to create the
    schema, and the loser gets an IntegrityError/OperationalError for a table or row the
    winner just made. A URL that cannot be opened is one UsageError."""
    from sqlalchemy.exc import IntegrityError, OperationalError, SQLAlchemyError

    interval, grace = heartbeat
    for attempt in range(attempts):
        try:
            return optuna.storages.RDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=interval,
                grace_period=grace,
                **{_callback_argument(optuna): _retry_callback(optuna)},
            )
        except (IntegrityError, OperationalError) as e:
            if attempt == attempts - 1:
                raise _storage_error(url, e) from None
            time.sleep(0.2 * (attempt + 1))
        except (SQLAlchemyError, ImportError, ValueError, TypeError) as e:
            raise _storage_error(url, e) from None
    raise AssertionError("unreachable")


JOURNAL = "journal://"
"""The scheme of an Optuna journal file: ``journal:///abs/study.log``, ``journal://rel.log``."""


def _open_journal(optuna, url: str):
    from optuna.storages.journal import JournalFileBackend

    path = Path(url.removeprefix(JOURNAL))
    if not path.name or not path.parent.is_dir():
        raise UsageError(
            f"--storage / tune.storage: {url!r}: expected journal:///PATH with PATH a file "
            "in an existing folder"
        )
    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def open_study(
    config: RunConfig,
    run_dir: Path,
    storage: str | None = None,
    create: bool = True,
    heartbeat: tuple[int, int] = (HEARTBEAT_S, GRACE_S),
):
    import optuna

    url = storage or config.tune.storage or f"sqlite:///{(run_dir / 'study.db').resolve()}"
    if url.startswith(JOURNAL):
        rdb = _open_journal(optuna, url)
    else:
        engine_kwargs = {"connect_args": {"timeout": 120}} if url.startswith("sqlite") else {}
        rdb = _open_storage(optuna, url, engine_kwargs, heartbeat=heartbeat)
    sampler = optuna.samplers.TPESampler(seed=config.tune.sampler_seed, constant_liar=True)
    pruner = _pruner(optuna, config)
    if not create:
        try:
            return optuna.load_study(
                study_name=config.name, storage=rdb, sampler=sampler, pruner=pruner
            )
        except KeyError:
            raise UsageError(f"{url}: no study named {config.name!r}; run it first") from None
    return optuna.create_study(
        study_name=config.name,
        storage=rdb,
        sampler=sampler,
        pruner=pruner,
        direction="minimize",
        load_if_exists=True,
    )


def _pruner(optuna, config: RunConfig):
    return optuna.pruners.MedianPruner(
        n_startup_trials=config.tune.startup_trials, n_warmup_steps=config.tune.warmup_epochs
    )


@contextlib.contextmanager
def heartbeats(study, trial) -> Iterator[None]:
    """Record ``trial``'s heartbeat every ``heartbeat_interval`` seconds from a thread while it
    runs (``study.optimize`` does this for its trials; an ask-and-tell loop must do it
    itself), so that a trial whose worker was killed goes stale and is retried. A storage
    without heartbeats (a journal file) gets none."""
    storage = study._storage  # Optuna keeps the storage and the trial id private
    interval = getattr(storage, "get_heartbeat_interval", lambda: None)()
    if interval is None:
        yield
        return
    stop = threading.Event()

    def beat() -> None:
        while True:
            storage.record_heartbeat(trial._trial_id)
            if stop.wait(interval):
                return

    thread = threading.Thread(target=beat, name=f"heartbeat-{trial.number}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def run_trial(config: RunConfig, run_dir: Path, trial, number: int | None = None) -> float:
    """Train one sampled configuration; its value is the lowest train+validation loss.
    ``number``: the trial's number in the study (default: ``trial.number``)."""
    import optuna

    number = trial.number if number is None else number
    params = suggest(trial, search_space(config))
    data = apply_overrides(to_dict(config), params)
    data["name"] = f"{config.name}/trial-{number:04d}"
    data["seeds"] = 1
    trial_config = from_dict(RunConfig, data)

    def report(epoch: int, row: dict[str, float]) -> None:
        value = row["sum_loss"] if not math.isnan(row["sum_loss"]) else row["train_loss"]
        trial.report(value, epoch)
        if trial.should_prune():
            raise optuna.TrialPruned(f"pruned at epoch {epoch}")

    folder = run_dir / "trials" / f"trial-{number:04d}"
    try:
        result = train(trial_config, folder, on_epoch=report)
    except optuna.TrialPruned:
        mark_status(folder, trial_config, "pruned")
        raise
    figures = [
        r["sum_loss"] if not math.isnan(r["sum_loss"]) else r["train_loss"] for r in result.history
    ]
    return min(figures)


def _quiet_optuna(optuna) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
    # Optuna warns that heartbeats are meant for Study.optimize; :func:`heartbeats` beats here
    warnings.filterwarnings("ignore", message="Heartbeat of storage", category=UserWarning)


def _start(config: RunConfig, run_dir: Path) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "config.yaml").exists():
        from flymimic.train.config import dump_yaml

        atomic_write_text(run_dir / "config.yaml", dump_yaml(config))


def _next_trial(study, config: RunConfig):
    """(the next trial, the number it retries or None), or None once the budget is spent.

    Before each trial, RUNNING trials whose heartbeat stopped (their worker was killed) are
    failed and queued again with the same parameters; a queued retry runs even when its number
    is beyond the budget, since it stands for a trial below it."""
    import optuna
    from optuna.trial import TrialState

    optuna.storages.fail_stale_trials(study)
    trial = study.ask()
    retry_of = study._storage.get_trial(trial._trial_id).system_attrs.get("failed_trial")
    if trial.number >= config.tune.trials and retry_of is None:
        trial.set_user_attr("over_budget", True)
        study.tell(trial, state=TrialState.FAIL)
        return None
    return trial, retry_of


def tune(
    config: RunConfig,
    run_dir: str | Path,
    storage: str | None = None,
    heartbeat: tuple[int, int] = (HEARTBEAT_S, GRACE_S),
) -> int:
    """Run trials until the study holds ``tune.trials`` of them; return how many this worker ran
    (see :func:`_next_trial` for the retries)."""
    import optuna

    run_dir = Path(run_dir)
    _start(config, run_dir)
    _quiet_optuna(optuna)
    study = open_study(config, run_dir, storage, heartbeat=heartbeat)
    ran = 0
    while (asked := _next_trial(study, config)) is not None:
        _run_and_tell(config, run_dir, study, *asked)
        ran += 1
    return ran


def _run_and_tell(config: RunConfig, run_dir: Path, study, trial, retry_of: int | None) -> None:
    """Train ``trial`` and tell the study how it ended (a failure is told, then raised)."""
    import optuna
    from optuna.trial import TrialState

    again = f" (retry of trial {retry_of})" if retry_of is not None else ""
    try:
        with heartbeats(study, trial):
            value = run_trial(config, run_dir, trial)
    except optuna.TrialPruned:
        study.tell(trial, state=TrialState.PRUNED)
        print(f"trial {trial.number}{again}: pruned")
    except BaseException:
        study.tell(trial, state=TrialState.FAIL)
        raise
    else:
        study.tell(trial, value)
        print(f"trial {trial.number}{again}: train+val {value:.4g}")


def tune_on_ray(
    config: RunConfig,
    run_dir: str | Path,
    storage: str | None = None,
    workers: int = 2,
    address: str | None = None,
) -> int:
    """Run the study's trials as Ray tasks, ``workers`` at once (each asking for one CPU, and a
    GPU when ``train.device`` is cuda), until it holds ``tune.trials``; return how many ran.
    This process asks, beats the trials' heartbeats and tells; the tasks train."""
    import optuna
    from optuna.trial import TrialState

    from flymimic.common.executors import Executor, map_with_files

    run_dir = Path(run_dir)
    _start(config, run_dir)
    _quiet_optuna(optuna)
    study = open_study(config, run_dir, storage)
    space = search_space(config)
    asked: list[tuple[Any, int | None, contextlib.ExitStack]] = []
    path = config.data.options.get("path")
    inputs = {"data": Path(path)} if isinstance(path, str) and Path(path).is_file() else {}

    def jobs() -> Iterator[tuple]:
        while (next_trial := _next_trial(study, config)) is not None:
            trial, retry_of = next_trial
            beating = contextlib.ExitStack()
            beating.enter_context(heartbeats(study, trial))
            asked.append((trial, retry_of, beating))
            params = dict(suggest(trial, space))
            complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            yield to_dict(config), trial.number, params, complete

    def told(index: int, outcome: tuple[str, float | None, dict[int, float]]) -> None:
        trial, retry_of, beating = asked[index]
        beating.close()
        state, value, figures = outcome
        for epoch, figure in sorted(figures.items()):
            trial.report(figure, epoch)
        again = f" (retry of trial {retry_of})" if retry_of is not None else ""
        if state == "failed":
            study.tell(trial, state=TrialState.FAIL)
            raise CommandFailed(f"trial {trial.number}{again} failed on its Ray worker: {value}")
        if state == "pruned":
            study.tell(trial, state=TrialState.PRUNED)
            print(f"trial {trial.number}{again}: pruned")
        else:
            study.tell(trial, value)
            print(f"trial {trial.number}{again}: train+val {value:.4g}")

    gpus = 1.0 if config.train.device.startswith("cuda") else 0.0
    executor = Executor("ray", workers, address, gpus=gpus)
    try:
        return len(map_with_files(executor, _trial_task, jobs(), run_dir, inputs, told))
    except BaseException:
        # the trials still running (ended by the failure or an interrupt) are failed and queued
        # again with their parameters, for the next run of the study to train
        for trial, _, beating in asked:
            beating.close()
            if study._storage.get_trial(trial._trial_id).state == TrialState.RUNNING:
                study.tell(trial, state=TrialState.FAIL)
                _retry_callback(optuna)(study, study._storage.get_trial(trial._trial_id))
        raise


def _trial_task(job: tuple, folder: Path, inputs: dict) -> tuple[str, Any, dict]:
    """One trial on a Ray worker: ("complete", "pruned" or "failed", its value or the error,
    its per-epoch figures); the error is returned, not raised, so that the driver knows whose
    it is. It prunes against an in-memory study of the complete trials it was sent, its parameters
    queued there so that :func:`run_trial` suggests them."""
    import optuna

    config_data, number, params, complete = job
    if "data" in inputs:  # this node's copy of the dataset
        config_data["data"]["options"]["path"] = str(inputs["data"])
    config = from_dict(RunConfig, config_data)
    _quiet_optuna(optuna)
    study = optuna.create_study(direction="minimize", pruner=_pruner(optuna, config))
    study.add_trials(complete)
    study.enqueue_trial(params)
    trial = study.ask()
    try:
        value = run_trial(config, folder, trial, number)
    except optuna.TrialPruned:
        return "pruned", None, _intermediate(study, trial)
    except Exception as e:  # noqa: BLE001 - any error of the trial is the driver's to report
        return "failed", " ".join(f"{type(e).__name__}: {e}".split())[:300], {}
    return "complete", value, _intermediate(study, trial)


def _intermediate(study, trial) -> dict[int, float]:
    return dict(study._storage.get_trial(trial._trial_id).intermediate_values)


def _report_figures(optuna: Any, plt: Any, study: Any, done: int, out: Path) -> list[str]:
    """history.png (one complete trial or more) and importance.png (two or more) under
    ``out``; the lines that say what was written."""
    lines = []
    if done:
        optuna.visualization.matplotlib.plot_optimization_history(study)
        plt.gcf().savefig(out / "history.png", dpi=100, bbox_inches="tight")
        plt.close("all")
        lines.append(f"wrote {out / 'history.png'}")
    if done >= 2:
        try:
            optuna.visualization.matplotlib.plot_param_importances(study)
            plt.gcf().savefig(out / "importance.png", dpi=100, bbox_inches="tight")
            lines.append(f"wrote {out / 'importance.png'}")
        except (RuntimeError, ValueError) as e:  # e.g. a parameter that never varied
            lines.append(f"no importance plot: {e}")
        plt.close("all")
    return lines


def report(config: RunConfig, run_dir: str | Path, storage: str | None = None, top: int = 5) -> str:
    """The best trials as text; history and importance plots as PNG under run_dir/report/."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    warnings.filterwarnings("ignore", message=".*is experimental", module="optuna")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.trial import TrialState

    _quiet_optuna(optuna)
    run_dir = Path(run_dir)
    study = open_study(config, run_dir, storage, create=False)
    done = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    pruned = sum(t.state == TrialState.PRUNED for t in study.get_trials(deepcopy=False))
    lines = [f"study {study.study_name}: {len(done)} complete, {pruned} pruned"]
    for t in sorted(done, key=lambda t: t.value)[:top]:
        params = ", ".join(
            f"{k.split('.')[-1]}={v:.4g}" if isinstance(v, float) else f"{k.split('.')[-1]}={v}"
            for k, v in t.params.items()
        )
        lines.append(f"  trial {t.number:>4}  train+val {t.value:.4g}  {params}")
    out = run_dir / "report"
    out.mkdir(exist_ok=True)
    # Optuna's plots switch matplotlib to its ggplot style for the whole process; the context
    # takes that back, so figures drawn after a report look as they do without one
    with matplotlib.rc_context():
        lines += _report_figures(optuna, plt, study, len(done), out)
    text = "\n".join(lines)
    atomic_write_text(out / "best_trials.txt", text + "\n")
    return text
