"""Bad scene specs are refused when read, each by one ConfigError naming the file and the key;
random specs give a scene or a ConfigError, never another exception."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flymimic.common.config import ConfigError
from flymimic.drone.world.scene import PRESET_DIR, instantiate, load_scene, scene_from_dict

GROUP = {"kind": "tree", "count": 3, "ring": [5, 10]}
VARIANTS = {"summer": {}, "winter": {"ground": {"material": "snow"}}}

# (what is wrong, the spec's fields besides name, the message expected after "FILE: ")
BAD_FIELDS = [
    ("wind.tau zero", {"wind": {"tau": 0}}, r"wind.tau: expected a finite number > 0, got 0.0"),
    ("wind.tau negative", {"wind": {"tau": -1}}, r"wind.tau: expected .* > 0, got -1.0"),
    (
        "reversed range",
        {"sky": {"ambient": [0.5, 0.3]}},
        r"sky.ambient: expected \[low, high\] with low <= high, got \[0.5, 0.3\]",
    ),
    ("negative count", {"groups": [{**GROUP, "count": -2}]}, r"groups\[0\].count: .*got -2.0"),
    (
        "count range below 0",
        {"groups": [{**GROUP, "count": [-3, 4]}]},
        r"groups\[0\].count\[0\]: expected a number in \[0, 1000\], got -3.0",
    ),
    ("huge count", {"groups": [{**GROUP, "count": 1e9}]}, r"groups\[0\].count: .*1000\]"),
    (
        "reversed ring",
        {"groups": [{**GROUP, "ring": [10, 5]}]},
        r"groups\[0\].ring: expected \[low, high\] with low <= high, got \[10.0, 5.0\]",
    ),
    ("negative ring", {"groups": [{**GROUP, "ring": [-4, 5]}]}, r"groups\[0\].ring\[0\]: .*>= 0"),
    ("negative fog", {"fog": {"density": -0.1}}, r"fog.density: expected .*>= 0, got -0.1"),
    ("colour above 1", {"ground": {"colour": [0.2, 1.4, 0.1]}}, r"ground.colour\[1\]: .*\[0, 1\]"),
    ("sky colour below 0", {"sky": {"zenith": [-0.1, 0.5, 0.5]}}, r"sky.zenith\[0\]: .*got -0.1"),
    ("fog colour", {"fog": {"colour": [2, 0, 0]}}, r"fog.colour\[0\]: expected a number in"),
    ("NaN", {"sky": {"glare": float("nan")}}, r"sky.glare: expected .*got nan"),
    ("inf", {"wind": {"mean": [float("inf"), 0]}}, r"wind.mean\[0\]: expected a finite number"),
    ("shadow above 1", {"sky": {"shadow_strength": 1.5}}, r"sky.shadow_strength: .*\[0, 1\]"),
    ("jitter", {"ground": {"colour_jitter": 2}}, r"ground.colour_jitter: .*\[0, 1\], got 2.0"),
    ("material", {"ground": {"material": "lava"}}, r"ground.material: expected one of .*'lava'"),
    ("negative seed", {"layout_seed": -1}, r"layout_seed: expected .*>= 0, got -1"),
    ("spacing", {"groups": [{**GROUP, "min_spacing": -1}]}, r"groups\[0\].min_spacing: .*>= 0"),
    ("kind", {"groups": [{"kind": "ufo"}]}, r"groups\[0\].kind: expected one of .*got 'ufo'"),
    ("no collect targets", {"collect_targets": []}, r"collect_targets: expected at least 1"),
    ("collect target", {"collect_targets": ["boat"]}, r"collect_targets\[0\]: .*got 'boat'"),
    ("collect ring 0", {"collect_ring": [0, 4]}, r"collect_ring\[0\]: expected .*> 0, got 0.0"),
    ("elevation", {"sky": {"sun_elevation_deg": 120}}, r"sky.sun_elevation_deg: .*\[-90, 90\]"),
    (
        "unknown param",
        {"groups": [{**GROUP, "params": {"hieght": [2, 3]}}]},
        r"groups\[0\].params.hieght: unknown key; allowed: height, ",
    ),
    (
        "negative height",
        {"groups": [{**GROUP, "params": {"height": [-2, 3]}}]},
        r"groups\[0\].params.height\[0\]: expected a finite number > 0, got -2.0",
    ),
    (
        "reversed height",
        {"groups": [{**GROUP, "params": {"height": [8, 3]}}]},
        r"groups\[0\].params.height: expected \[low, high\] with low <= high, got \[8.0, 3.0\]",
    ),
    (
        "height not a pair",
        {"groups": [{**GROUP, "params": {"height": 4}}]},
        r"groups\[0\].params.height: expected a list of 2 values .* got 4",
    ),
    (
        "probability",
        {"groups": [{**GROUP, "params": {"canopy_probability": 1.2}}]},
        r"groups\[0\].params.canopy_probability: expected a number in \[0, 1\], got 1.2",
    ),
    (
        "empty colours",
        {"groups": [{**GROUP, "params": {"canopy_colours": []}}]},
        r"groups\[0\].params.canopy_colours: expected at least 1 item",
    ),
    (
        "tree kind",
        {"groups": [{**GROUP, "params": {"kinds": ["palm"]}}]},
        r"groups\[0\].params.kinds: expected a list of one of 'broadleaf', .*'palm'",
    ),
    (
        "floors",
        {"groups": [{"kind": "building", "params": {"floors": [3, 3]}}]},
        r"groups\[0\].params.floors: expected \[low, high\] with low < high, got \[3, 3\]",
    ),
    (
        "chair style",
        {"groups": [{"kind": "chair", "params": {"style": "throne"}}]},
        r"groups\[0\].params.style: expected one of 'camping', 'patio', 'stool'",
    ),
    (
        "target params",
        {"groups": [{"kind": "red_bag", "params": {"colour": [1, 0, 0]}}]},
        r"groups\[0\].params.colour: unknown key; allowed: $",
    ),
    (
        "weights name no variant",
        {"variants": VARIANTS, "variant_weights": {"autumn": 1}},
        r"variant_weights.autumn: expected a variant's name \(summer, winter\), got 'autumn'",
    ),
    (
        "weights without variants",
        {"variant_weights": {"autumn": 1}},
        r"variant_weights.autumn: expected a variant's name \(the scene has none\)",
    ),
    (
        "negative weight",
        {"variants": VARIANTS, "variant_weights": {"winter": -1}},
        r"variant_weights.winter: expected .*>= 0, got -1",
    ),
    (
        "all weights 0",
        {"variants": VARIANTS, "variant_weights": {"winter": 0, "summer": 0}},
        r"variant_weights: expected at least one weight more than 0",
    ),
    (
        "bad variant",
        {"variants": {**VARIANTS, "storm": {"wind": {"tau": 0}}}},
        r"variants.storm \(merged over the scene\): wind.tau: expected .*> 0, got 0.0",
    ),
    (
        "variant unknown key",
        {"variants": {"storm": {"wnd": {}}}},
        r"variants.storm \(merged over the scene\): wnd: unknown key",
    ),
    (
        "variant group not a mapping",
        {"groups": [GROUP], "variants": {"storm": {"groups": [5]}}},
        r"variants.storm: groups\[0\]: expected a mapping with a kind, got 5",
    ),
    (
        "variant bad param",
        {
            "groups": [GROUP],
            "variants": {"fall": {"groups": [{"kind": "tree", "params": {"x": 1}}]}},
        },
        r"variants.fall \(merged over the scene\): groups\[0\].params.x: unknown key",
    ),
]


@pytest.mark.parametrize(
    ("fields", "message"), [c[1:] for c in BAD_FIELDS], ids=[c[0] for c in BAD_FIELDS]
)
def test_a_bad_field_is_refused_by_file_and_key(tmp_path, fields, message):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"name": "bad", **fields}))
    with pytest.raises(ConfigError, match=rf"^{path}: {message}"):
        load_scene(path)


BAD_FILES = [
    ("invalid YAML", "name: [unclosed\n", r"not valid YAML"),
    ("a list", "- name: x\n", r"expected a mapping at the top level"),
    ("extends a number", "extends: 5\nname: x\n", r"extends: expected a preset's name .*got 5"),
    ("extends nothing", "extends: nowhere.yaml\nname: x\n", r"nowhere.yaml: cannot read"),
    ("extends no preset", "extends: moon\nname: x\n", r"extends: unknown environment 'moon'"),
    ("no name", "description: x\n", r"name: missing; it has no default"),
]


@pytest.mark.parametrize(
    ("text", "message"), [c[1:] for c in BAD_FILES], ids=[c[0] for c in BAD_FILES]
)
def test_a_bad_file_is_refused_by_name(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as err:
        load_scene(path)
    assert str(tmp_path) in str(err.value)


def test_a_bad_field_of_an_extended_scene_names_the_file_that_extends_it(tmp_path):
    (tmp_path / "base.yaml").write_text("name: base\nwind: {tau: 1.0}\n")
    (tmp_path / "child.yaml").write_text("extends: base.yaml\nwind: {tau: -2}\n")
    with pytest.raises(ConfigError, match=r"child.yaml: wind.tau: expected .*> 0, got -2.0"):
        load_scene(tmp_path / "child.yaml")


def test_every_variant_is_checked_when_read_not_when_drawn():
    spec = {"name": "x", "variants": {f"v{i}": {} for i in range(7)}}
    spec["variants"]["v7"] = {"fog": {"density": [0.3, 0.1]}}
    with pytest.raises(ConfigError, match=r"variants.v7 .*fog.density: expected \[low, high\]"):
        scene_from_dict(spec)


def test_an_unknown_variant_asked_for_is_a_config_error():
    spec = scene_from_dict({"name": "x", "variants": VARIANTS})
    with pytest.raises(ConfigError, match=r"variant: expected one of summer, winter .*'fall'"):
        spec.variant("fall")


# -- random specs ------------------------------------------------------------------------------

KEYS = [
    "name",
    "ground",
    "sky",
    "fog",
    "wind",
    "groups",
    "variants",
    "variant_weights",
    "kind",
    "count",
    "ring",
    "params",
    "height",
    "colour",
    "tau",
    "extends",
    "target",
    "material",
]
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.sampled_from(["tree", "snow", "red_bag", "winter", "brick"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.sampled_from(KEYS), st.text(max_size=5)), inner, max_size=4),
    ),
    max_leaves=20,
)


def _only_config_errors(data, source="<random>"):
    try:
        scene_from_dict(data, source)
    except ConfigError:
        pass


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(KEYS), values, max_size=6))
def test_random_mappings_give_a_scene_or_a_config_error(data):
    _only_config_errors({"name": "r", **data})
    _only_config_errors(data)


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=60))
def test_random_yaml_text_gives_a_scene_or_a_config_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("yaml") / "random.yaml"
    path.write_text(text)
    try:
        load_scene(path)
    except ConfigError:
        pass


def _paths(node, prefix=()):
    """Every dotted path (as a tuple of keys / indices) inside a nested mapping."""
    yield prefix
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else []
    )
    for k, v in items:
        yield from _paths(v, (*prefix, k))


WOODS = yaml.safe_load((PRESET_DIR / "training_woods.yaml").read_text())
WOODS_PATHS = [p for p in _paths(WOODS) if p]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(WOODS_PATHS), values, st.integers(0, 2**31))
def test_a_preset_with_one_value_changed_loads_and_flies_or_is_refused(path, value, seed):
    """A spec that is read without a refusal can be laid out, for every variant."""
    data = copy.deepcopy(WOODS)
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    try:
        spec = scene_from_dict(data, "<mutated>")
    except ConfigError:
        return
    for variant in [None, *spec.variants]:
        inst = instantiate(spec, seed, variant=variant)
        assert np.isfinite(inst.wind_sigma)
