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
