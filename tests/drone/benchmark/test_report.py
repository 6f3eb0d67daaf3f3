"""The look-alike table: one column per environment, with · without in each cell."""

from flymimic.drone.benchmark.report import _lookalike_table as lookalike_table


def _cell(successes, flights, twin_successes, twin_flights):
    return {
        "flights": flights,
        "outcomes": {"success": successes},
        "lookalike_starts": {"successes": twin_successes, "flights": twin_flights},
    }


def test_one_column_per_environment_with_the_twin_and_without():
    table = {
        "expert": {"woods": _cell(9, 10, 2, 3), "patio": _cell(10, 10, 0, 0)},
        "cfc": {"woods": _cell(4, 10, 0, 3), "patio": _cell(5, 10, 0, 0)},
    }
    lines = lookalike_table(table)
    rows = [line for line in lines if line.startswith("|")]
    assert rows[0] == "| policy | woods |"  # patio: no flight began with a twin in view
    assert rows[2:] == ["| expert | 2/3 · 7/7 |", "| cfc | 0/3 · 4/7 |"]
    assert lookalike_table({"cfc": {"patio": _cell(5, 10, 0, 0)}}) == []


def _rate(successes, flights=20):
    from flymimic.common.stats import wilson_interval

    return {"success_rate": successes / flights, "ci95": list(wilson_interval(successes, flights))}


def test_the_report_names_the_learned_rows_that_beat_the_threshold_baseline():
    from flymimic.drone.benchmark.report import _threshold, beats_threshold

    closed = {
        "expert": {"woods": _rate(20), "patio": _rate(20)},
        "threshold": {"woods": _rate(10), "patio": _rate(4)},
        "cfc": {"woods": _rate(19), "patio": _rate(5)},
        "lstm": {"woods": _rate(1), "patio": _rate(4)},
    }
    assert beats_threshold(closed, closed["threshold"]) == {"cfc": ["woods", "patio"], "lstm": []}
    r = {
        "closed_loop": closed,
        "range": {"threshold": {"10": _rate(5, 5)}, "cfc": {"10": _rate(5, 5)}},
        "no_synthetic": {"cfc": {"woods": _rate(10), "patio": _rate(0)}},
    }
    lines = _threshold(r)
    assert "| cfc | +45 ▲ | +5 |" in lines and "| lstm | -45 ▼ | +0 |" in lines
    assert "Above the baseline in every column: cfc; in at least one: cfc." in lines
    assert "| cfc | +0 |" in lines  # without Algorithm 1: against the same baseline
    assert lines[-1].startswith("Above the baseline in every column: none")
    assert _threshold({"closed_loop": {"cfc": closed["cfc"]}}) == []  # metrics from before the row


def test_the_recipe_says_whether_the_cores_trained_at_table_4_1s_rates():
    from flymimic.drone.benchmark.report import _learning_rate

    assert (
        _learning_rate(["data.window=32"]) == "learning rate and its decay per core: Table 4.1's; "
    )
    one = _learning_rate(["train.lr=2e-3", "train.steps=240"])
    assert one == "learning rate 2e-3 for every core, decay Table 4.1's; "


def test_an_ablation_not_run_is_said_so_not_drawn_as_an_empty_table():
    from flymimic.drone.benchmark.report import _tables, _threshold

    closed = {"threshold": {"woods": _rate(10)}, "cfc": {"woods": _rate(19)}}
    r = {
        "closed_loop": closed,
        "range": {"threshold": {"10": _rate(5, 5)}, "cfc": {"10": _rate(5, 5)}},
        "no_synthetic": {},
        "config": {"profile": {"envs": ["woods"], "range_distances": [10.0], "range_env": "woods"}},
    }
    tables = _tables(r)
    assert tables[-1] == "Not run (`--no-synthetic-archs` named no architecture)."
    assert "without Algorithm 1:" not in _threshold(r)
