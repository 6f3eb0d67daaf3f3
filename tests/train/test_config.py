from pathlib import Path

import pytest

from flymimic.train.config import ConfigError, load_config, parse_overrides
from flymimic.train.trainer import build_model, prepare_data


def test_defaults_are_table_4_4():
    c = load_config()
    assert (c.data.window, c.data.shift, c.data.stride, c.data.batch_size) == (64, 16, 1, 128)
    assert (c.data.validation_split, c.train.epochs, c.train.select_by) == (0.05, 100, "train")


def test_yaml_file_and_dotted_overrides(tmp_path):
    f = tmp_path / "run.yaml"
    f.write_text("name: x\nmodel: {name: lstm, hparams: {units: 8}}\ntrain: {lr: 1e-3}\n")
    c = load_config(f, ["--train.lr", "3e-4", "model.hparams.units=16", "--data.window=8"])
    assert (c.name, c.model.name, c.train.lr) == ("x", "lstm", 3e-4)
    assert c.model.hparams == {"units": 16} and c.data.window == 8
    assert parse_overrides(["a.b=null", "--c", "[1, 2]"]) == [("a.b", None), ("c", [1, 2])]


def test_unknown_key_is_refused_with_its_name_and_the_allowed_keys(tmp_path):
    with pytest.raises(ConfigError, match=r"train\.lrr: unknown key; allowed: epochs, steps, lr"):
        load_config(None, ["train.lrr=1"])
    f = tmp_path / "bad.json"
    f.write_text('{"dataa": {}}')
    with pytest.raises(ConfigError, match=r"bad\.json: dataa: unknown key; allowed: name, seed"):
        load_config(f)


def test_wrong_types_and_choices_are_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"data\.window: expected an integer, got 'long'"):
        load_config(None, ["data.window=long"])
    with pytest.raises(
        ConfigError, match=r"train\.select_by: expected one of 'train', 'val', 'sum'"
    ):
        load_config(None, ["train.select_by=best"])
    with pytest.raises(ConfigError, match=r"train\.grad_clip: expected a number or null"):
        load_config(None, ["train.grad_clip=[1]"])
    with pytest.raises(ConfigError, match=r"train\.progress: expected true or false"):
        load_config(None, ["train.progress=3"])


def test_unknown_model_hyperparameter_names_the_allowed_ones(tiny_config):
    config = tiny_config("model.hparams={unitz: 3}")
    with pytest.raises(ConfigError, match="model.hparams: .*unitz.*allowed: units"):
        build_model(config, prepare_data(config))


def test_unknown_task_option_is_named(tiny_config):
    with pytest.raises(ValueError, match=r"data\.options\.epsiodes: unknown option.*episodes"):
        prepare_data(tiny_config("data.options={epsiodes: 3}"))


def test_objective_names_come_from_the_registry():
    from flymimic.train.config import ConfigError, RunConfig, from_dict
    from flymimic.train.objectives import OBJECTIVES

    for name in OBJECTIVES:
        assert from_dict(RunConfig, {"objective": {"name": name}}).objective.name == name
    with pytest.raises(ConfigError, match="objective.name: expected one of 'mse'.*got 'l1'"):
        from_dict(RunConfig, {"objective": {"name": "l1"}})


def test_task_objectives_resolve_lazily_by_name():
    """train/ imports no task package: a task's objective is found by name on first use."""
    from flymimic.train.objectives import make_objective

    objective = make_objective("drone_mse")
    assert type(objective).__name__ == "DroneMSE"


PREMOVE = Path(__file__).parents[1] / "fixtures" / "runs" / "drone_premove"


def test_an_old_run_config_with_training_settings_in_hparams_is_migrated(tmp_path):
    import yaml

    from flymimic.train.trainer import read_run_config

    data = yaml.safe_load((PREMOVE / "config.yaml").read_text())
    data["model"]["hparams"].update(init_from="runs/pre", head_from="runs/donor", freeze_head=True)
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(data))
    config = read_run_config(tmp_path)
    assert (config.train.init_from, config.train.head_from) == ("runs/pre", "runs/donor")
    assert config.train.freeze_head is True
    assert set(config.model.hparams) == set(data["model"]["hparams"]) - {
        "init_from",
        "head_from",
        "freeze_head",
    }
    assert config.model.hparams["head"] == data["model"]["hparams"]["head"]


def test_a_dotted_hparams_override_is_migrated_after_it_is_applied():
    old = load_config(PREMOVE / "config.yaml", [f"model.hparams.init_from={PREMOVE}"])
    new = load_config(PREMOVE / "config.yaml", [f"train.init_from={PREMOVE}"])
    assert old == new and old.train.init_from == str(PREMOVE)
    assert "init_from" not in old.model.hparams


def test_a_training_setting_given_twice_must_agree():
    with pytest.raises(ConfigError, match="model.hparams.init_from: 'a' contradicts train"):
        load_config(None, ["model.hparams.init_from=a", "train.init_from=b"])
    same = load_config(None, ["model.hparams.init_from=a", "train.init_from=a"])
    assert same.train.init_from == "a"


EXAMPLES = sorted((Path(__file__).parents[2] / "examples").glob("*.yaml"))


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_config_loads_and_its_tuned_keys_exist(example):
    from flymimic.train.tune import search_space

    config = load_config(example)
    for key, spec in search_space(config).items():
        value = spec["choices"][0] if spec["type"] == "categorical" else spec["low"]
        tried = load_config(example, [(key, value)])  # an unknown run-config key is refused
        if not key.startswith("model.hparams."):
            section, name = key.split(".")
            assert getattr(getattr(tried, section), name) == value
