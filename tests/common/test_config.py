"""The one strict config reader: unknown keys and wrong types refused with the dotted key."""

from dataclasses import dataclass, field
from typing import Literal

import pytest

from flymimic.common.config import ConfigError, from_dict, read_file


@dataclass
class Inner:
    lr: float = 1e-3
    mode: Literal["a", "b"] = "a"
    size: tuple[float, float] = (1.0, 2.0)
    steps: int | None = None


@dataclass
class Outer:
    name: str = "run"
    inner: Inner = field(default_factory=Inner)
    tags: list[str] = field(default_factory=list)
    options: dict = field(default_factory=dict)


def test_defaults_and_a_round_trip_of_every_kind_of_field():
    assert from_dict(Outer, {}) == Outer()
    data = {
        "name": "x",
        "inner": {"lr": 2, "mode": "b", "size": [3, 4], "steps": 5},
        "tags": ["p"],
        "options": {"k": [1]},
    }
    got = from_dict(Outer, data)
    assert got == Outer("x", Inner(2.0, "b", (3.0, 4.0), 5), ["p"], {"k": [1]})
    assert isinstance(got.inner.lr, float) and isinstance(got.inner.size, tuple)


def test_yaml_1_1_exponents_read_as_strings_are_numbers():
    assert from_dict(Inner, {"lr": "3e-4"}).lr == 3e-4


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"inner": {"lrr": 1}}, "inner.lrr: unknown key; allowed: lr, mode, size, steps"),
        ({"inner": {"lr": "fast"}}, "inner.lr: expected a number, got 'fast'"),
        ({"inner": {"lr": True}}, "inner.lr: expected a number, got True"),
        ({"inner": {"mode": "c"}}, "inner.mode: expected one of 'a', 'b', got 'c'"),
        ({"inner": {"size": [1, 2, 3]}}, "inner.size: expected a list of 2 values"),
        ({"inner": {"steps": 2.5}}, "inner.steps: expected an integer or null, got 2.5"),
        ({"tags": ["a", 3]}, "tags[1]: expected a string, got 3"),
        ({"inner": [1]}, "inner: expected a mapping with keys lr, mode, size, steps, got [1]"),
        ({"options": [1]}, "options: expected a mapping, got [1]"),
    ],
)
def test_bad_values_are_refused_with_the_dotted_key_and_what_is_allowed(data, message):
    with pytest.raises(ConfigError) as err:
        from_dict(Outer, data)
    assert str(err.value).startswith(message)


def test_the_file_is_named_before_the_key():
    with pytest.raises(ConfigError, match=r"^run\.yaml: inner\.lr: expected a number"):
        from_dict(Outer, {"inner": {"lr": "x"}}, where="run.yaml")


def test_a_check_of_a_config_class_reaches_the_caller_as_it_named_itself():
    @dataclass
    class Checked:
        n: int = 1

        def __post_init__(self):
            if self.n < 1:
                raise ConfigError(f"part.n: must be at least 1, got {self.n}")

    @dataclass
    class Holder:
        part: Checked = field(default_factory=Checked)

    with pytest.raises(ConfigError, match=r"^run.yaml: part\.n: must be at least 1, got 0$"):
        from_dict(Holder, {"part": {"n": 0}}, where="run.yaml")


@pytest.mark.parametrize(
    ("text", "suffix", "message"),
    [
        ("a: [1", ".yaml", "not valid YAML"),
        ("{", ".json", "not valid JSON"),
        ("- 1\n- 2\n", ".yaml", "expected a mapping at the top level"),
    ],
)
def test_broken_files_are_named(tmp_path, text, suffix, message):
    path = tmp_path / f"config{suffix}"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as err:
        read_file(path)
    assert str(err.value).startswith(str(path))


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="missing.yaml: cannot read"):
        read_file(tmp_path / "missing.yaml")
    assert read_file(_empty(tmp_path)) == {}


def _empty(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("")
    return path


def test_a_field_without_a_default_must_be_given():
    @dataclass
    class Needs:
        modes: list[str]
        rate: float = 1.0

    with pytest.raises(ConfigError, match=r"^b\.yaml: modes: missing; it has no default$"):
        from_dict(Needs, {"rate": 2}, where="b.yaml")
