"""Algorithm 2's run configurations: each core at its Table 4.1 learning rate and decay."""

import pytest

from flymimic.drone.benchmark.profiles import ARCHS
from flymimic.drone.learn.training import PROFILES, TABLE_4_1, phase_config
from flymimic.train.config import TrainSection, parse_overrides

# Table 4.1 of the thesis, read block by block with the caption under each: (a) NCP,
# (c) Sparse-CfC, (e) GRU-ODE, (g) LSTM, (b) CfC, (d) CT-RNN, (f) LTC, (h) TCN
THESIS_TABLE_4_1 = {
    "ncp": (2.91e-4, 0.97, None),
    "sparse_cfc": (4.79e-4, 0.96, None),
    "gruode": (9.25e-4, 0.93, None),
    "lstm": (2.90e-4, 0.98, None),
    "cfc": (1.83e-4, 0.91, 4.23e-8),
    "ctrnn": (2.92e-4, 0.85, None),
    "ltc": (5.06e-4, 0.85, None),
    "tcn": (2.90e-4, 0.98, None),
}


def _config(model, *overrides):
    return phase_config(
        model, PROFILES["tiny"], "run", 0, {}, 1, 1, parse_overrides(list(overrides)), False
    )


def test_table_4_1_is_the_thesis_table_for_every_benchmarked_core():
    assert set(TABLE_4_1) == set(ARCHS) == set(THESIS_TABLE_4_1)
    for arch, (lr, decay, weight_decay) in THESIS_TABLE_4_1.items():
        row = {"lr": lr, "lr_decay": decay}
        if weight_decay is not None:
            row["weight_decay"] = weight_decay
        assert TABLE_4_1[arch] == row


@pytest.mark.parametrize("arch", sorted(THESIS_TABLE_4_1))
def test_each_core_trains_at_its_table_4_1_rate_and_decay(arch):
    lr, decay, weight_decay = THESIS_TABLE_4_1[arch]
    t = _config(arch).train
    assert (t.lr, t.lr_decay, t.decay_steps) == (lr, decay, None)  # decayed once per epoch
    assert t.weight_decay == (TrainSection().weight_decay if weight_decay is None else weight_decay)


def test_an_override_wins_over_the_table_and_leaves_the_rest_of_it():
    t = _config("cfc", "train.lr=2e-3").train
    assert (t.lr, t.lr_decay, t.weight_decay) == (2e-3, 0.91, 4.23e-8)
    t = _config("cfc", "train.lr_decay=1.0", "train.weight_decay=0").train
    assert (t.lr, t.lr_decay, t.weight_decay) == (1.83e-4, 1.0, 0.0)


def test_a_core_outside_the_table_trains_at_the_run_config_defaults():
    t, default = _config("gru").train, TrainSection()
    assert (t.lr, t.lr_decay, t.weight_decay) == (default.lr, default.lr_decay, 0.0)


def test_wired_cores_train_with_their_drone_settings():
    from flymimic.drone.learn.training import CORE_HPARAMS
    from flymimic.drone.policies.learned import pixel_policy_model

    assert CORE_HPARAMS == {
        "ncp": {"output_scale": 3.0, "time_unit": 0.1},
        "sparse_cfc": {"output_scale": 3.0},
    }
    for arch, settings in CORE_HPARAMS.items():
        hparams = _config(arch).model.hparams
        assert {k: hparams[k] for k in settings} == settings
        core = {k: v for k, v in hparams.items() if k != "head"}
        model = pixel_policy_model(arch, 64, 96, **core)
        weight = model.core.output_w if arch == "ncp" else model.core.readout.weight
        assert (weight == settings["output_scale"]).all()  # the outputs reach +- 3 std
        if arch == "ncp":
            assert model.core.config.time_unit == 0.1  # a unit of the ODE's time per frame
    assert "output_scale" not in _config("cfc").model.hparams  # a linear readout: unbounded
    # an override wins: ncps's initialisation
    hparams = _config("ncp", "model.hparams.output_scale=1.0").model.hparams
    assert (hparams["output_scale"], hparams["time_unit"]) == (1.0, 0.1)


def test_a_run_from_trained_weights_keeps_the_settings_they_were_trained_with(tmp_path):
    from flymimic.drone.learn.training import core_hparams
    from flymimic.drone.policies.learned import pixel_policy_model
    from flymimic.nn import checkpoint

    # time_unit changes what the weights compute: a DAgger round from a policy trained at
    # ncps's time unit must not run it at another
    checkpoint.save(pixel_policy_model("ncp", 64, 96), tmp_path / "old" / "checkpoints" / "best")
    assert core_hparams("ncp", tmp_path / "old") == {"output_scale": 1.0, "time_unit": 1.0}
    new = pixel_policy_model("ncp", 64, 96, **core_hparams("ncp"))
    checkpoint.save(new, tmp_path / "new")
    assert core_hparams("ncp", tmp_path / "new") == {"output_scale": 3.0, "time_unit": 0.1}
    hparams = phase_config(
        "ncp", PROFILES["tiny"], "run", 0, {}, 1, 1, [], False, init_from=tmp_path / "old"
    ).model.hparams
    assert (hparams["output_scale"], hparams["time_unit"]) == (1.0, 1.0)
