from pathlib import Path

import numpy as np
import pytest

from flymimic.drone.world.scene import available_scenes, instantiate, load_scene, scene_from_dict

PRESETS = ["alternative_woods", "training_woods", "urban_lawn", "urban_patio"]


def test_four_thesis_environments_are_presets():
    # and scenes of ours: two training scenes (the jittered and the randomised woods), a
    # validation scene, two ground swaps and a training scene with distractor chairs
    ours = ["training_woods_jittered", "training_woods_randomised", "heldout_plaza"]
    ours += ["patio_grey_ground", "woods_brick_ground", "woods_randomised_chairs"]
    assert available_scenes() == sorted([*PRESETS, *ours])


def test_training_woods_has_the_three_seasons():
    spec = load_scene("training_woods")
    assert sorted(spec.variants) == ["fall", "summer", "winter"]
    winter = instantiate(spec, 0, variant="winter")
    assert winter.ground.material == "snow"
    assert {instantiate(spec, s).variant for s in range(12)} == {"fall", "summer", "winter"}


def test_same_seed_same_world_and_fixed_layout_is_shared_between_flights():
    spec = load_scene("training_woods")
    a, b = instantiate(spec, 4, variant="summer"), instantiate(spec, 4, variant="summer")
    assert a.primitives == b.primitives

    def trees(inst):
        return {(round(x, 3), round(y, 3)) for k, x, y, _ in inst.footprints if k == "tree"}  # noqa: E731

    assert trees(instantiate(spec, 1, variant="summer")) == trees(
        instantiate(spec, 2, variant="summer")
    )


def test_corridor_is_kept_clear_of_objects():
    spec = load_scene("alternative_woods")
    start = np.array([-12.0, 0.0])
    inst = instantiate(spec, 0, corridors=[(start, np.zeros(2))])
    for kind, x, y, _ in inst.footprints:
        if kind == "tree":
            # distance to the segment from start to target (the x axis from -12 to 0)
            d = np.hypot(x - np.clip(x, -12, 0), y)
            assert d > 2.9


def test_patio_has_red_distractor_chairs_near_the_target():
    inst = instantiate(load_scene("urban_patio"), 0)
    chairs = [(x, y) for k, x, y, _ in inst.footprints if k == "chair"]
    assert len(chairs) >= 3
    assert all(np.hypot(x, y) < 7 for x, y in chairs)
    assert "red_camping_chair" in inst.targets


def test_unknown_keys_kinds_and_targets_are_refused_by_name():
    with pytest.raises(ValueError, match=r"<dict>: colour_typo: unknown key; allowed: name, "):
        scene_from_dict({"name": "x", "colour_typo": 1})
    with pytest.raises(
        ValueError, match=r"groups\[0\].kind: expected one of .*'tree', got 'spaceship'"
    ):
        scene_from_dict({"name": "x", "groups": [{"kind": "spaceship"}]})
    with pytest.raises(ValueError, match="<dict>: target: expected one of .*, got 'blue_bag'"):
        scene_from_dict({"name": "x", "target": "blue_bag"})
    with pytest.raises(ValueError, match="unknown environment 'moon'"):
        load_scene("moon")


def test_a_new_environment_is_a_yaml_file(tmp_path):
    f = tmp_path / "beach.yaml"
    f.write_text(
        "name: beach\nground: {material: matte, colour: [0.9, 0.85, 0.6]}\n"
        "groups:\n  - {kind: rock, count: 5, ring: [4, 10]}\n"
    )
    inst = instantiate(load_scene(f), 0)
    assert sum(k == "rock" for k, *_ in inst.footprints) == 5


def test_ground_colour_jitter_moves_only_the_ground_and_stays_in_bounds():
    base = {
        "name": "x",
        "ground": {"material": "matte", "colour": [0.5, 0.3, 0.02]},
        "groups": [{"kind": "rock", "count": 4, "ring": [3, 8]}],
    }
    still = scene_from_dict(base)
    jittered = scene_from_dict({**base, "ground": {**base["ground"], "colour_jitter": 0.1}})
    colours = []
    for seed in range(40):
        a, b = instantiate(still, seed), instantiate(jittered, seed)
        assert a.ground.colour == (0.5, 0.3, 0.02)
        # the same objects, light and wind: the jitter is drawn after everything else
        assert a.primitives == b.primitives and a.wind_sigma == b.wind_sigma
        assert all(np.array_equal(a.lighting[k], b.lighting[k]) for k in a.lighting)
        colours.append(b.ground.colour)
    c = np.array(colours)
    assert (
        np.all(np.abs(c - [0.5, 0.3, 0.02]) <= 0.1 + 1e-12) and c.min() >= 0.0
    )  # blue clipped at 0
    assert np.all(c.max(0) - c.min(0) > 0.1)  # every channel moves, from flight to flight
    assert instantiate(jittered, 3).ground.colour == instantiate(jittered, 3).ground.colour


def test_a_variant_inherits_the_ground_jitter_and_keeps_its_own_colour():
    spec = scene_from_dict(
        {
            "name": "x",
            "ground": {"material": "leaves", "colour": [0.3, 0.3, 0.1], "colour_jitter": 0.05},
            "variants": {"snowy": {"ground": {"material": "snow", "colour": [0.9, 0.9, 0.9]}}},
        }
    )
    snowy = spec.variant("snowy").ground
    assert snowy.colour_jitter == 0.05 and snowy.colour == (0.9, 0.9, 0.9)
    colours = {instantiate(spec, s, variant="snowy").ground.colour for s in range(3)}
    assert len(colours) == 3 and all(abs(c - 0.9) <= 0.05 + 1e-12 for col in colours for c in col)


def test_ground_colour_jitter_out_of_range_is_refused():
    with pytest.raises(
        ValueError, match=r"ground.colour_jitter: expected a number in \[0, 1\], got 1.5"
    ):
        scene_from_dict({"name": "x", "ground": {"colour_jitter": 1.5}})


DIAGNOSIS = Path(__file__).parents[3] / "examples" / "scenes" / "diagnosis"


def _positions(inst, kind):
    """Sorted (x, y) of a flight's objects of one kind."""
    return sorted((x, y) for k, x, y, _ in inst.footprints if k == kind)


@pytest.mark.parametrize(
    "name, source, preset, jitter",
    [
        ("patio_grey_ground", "patio_grey_ground", "urban_patio", 0.0),
        ("woods_brick_ground", "woods_brick_ground", "training_woods", 0.0),
        ("training_woods_jittered", "training_woods_jittered", "training_woods", 0.15),
    ],
)
def test_the_documented_scenes_change_only_the_ground(name, source, preset, jitter):
    spec = load_scene(source)
    base = load_scene(preset)
    assert spec.name == name
    for variant in [None, *base.variants]:
        a, b = instantiate(spec, 5, variant=variant), instantiate(base, 5, variant=variant)
        assert a.primitives == b.primitives and a.targets.keys() == b.targets.keys()
        assert a.ground.material == b.ground.material and a.ground.colour != b.ground.colour
    assert spec.ground.colour_jitter == jitter


def test_the_diagnosis_scene_files_parse_and_change_what_their_names_say():
    # examples/scenes/diagnosis: one change each to the patio or the woods
    # (docs/experiments/drone-benchmark.md)
    files = {f.stem: load_scene(f) for f in sorted(DIAGNOSIS.glob("*.yaml"))}
    assert len(files) == 10 and all(spec.name == name for name, spec in files.items())
    kinds = lambda spec: {g.kind: g.count for g in spec.groups}  # noqa: E731
    assert (
        kinds(files["patio_nochairs"])["chair"] == 0
        and kinds(load_scene("urban_patio"))["chair"] != 0
    )
    assert {k for k, n in kinds(files["patio_bare"]).items() if n != 0} == {"chair"}
    assert files["patio_bare_grassmat"].ground.material == "grass"
    assert files["patio_bare_grassmat"].ground.colour == load_scene("urban_patio").ground.colour
    open_brick = files["woods_open_brickmat"]
    assert {open_brick.variant(v).ground.material for v in open_brick.variants} == {"brick"}
    assert {k for k, n in kinds(open_brick).items() if n != 0} == {"rock"}


@pytest.mark.slow  # many scene samples, ~2 s: CI runs it after the default suite
def test_the_randomised_woods_keep_the_geometry_and_draw_ground_glare_and_shadows_per_flight():
    spec, base = load_scene("training_woods_randomised"), load_scene("training_woods")
    seen = []
    for seed in range(30):
        a, b = instantiate(spec, seed), instantiate(base, seed)
        assert a.variant == b.variant and a.primitives == b.primitives
        assert np.max(np.abs(np.subtract(a.ground.colour, b.ground.colour))) <= 0.3 + 1e-9
        assert 0.0 <= a.lighting["glare"] <= 0.5 and 0.25 <= a.lighting["shadow_strength"] <= 0.65
        seen.append(
            (
                a.ground.colour[0] - b.ground.colour[0],
                a.lighting["glare"],
                a.lighting["shadow_strength"],
            )
        )
    lo, hi = np.min(seen, axis=0), np.max(seen, axis=0)
    # the whole ranges are drawn from, not a corner of them
    assert lo[0] < -0.2 and hi[0] > 0.2 and hi[1] - lo[1] > 0.3 and hi[2] - lo[2] > 0.25
    assert base.sky.glare == 0.0 and instantiate(base, 0).lighting["glare"] == 0.0


def test_the_woods_with_distractor_chairs_move_them_every_flight_and_keep_the_trees():
    spec = load_scene("woods_randomised_chairs")
    assert spec.ground.colour_jitter == 0.3 and spec.sky.glare == (0.0, 0.5)
    layouts = []
    for seed in range(6):
        a = instantiate(spec, seed, variant="summer")
        assert _positions(a, "tree") == _positions(
            instantiate(load_scene("training_woods"), seed, variant="summer"), "tree"
        )
        near = [np.hypot(x, y) for x, y in _positions(a, "chair")]
        assert 1 <= len(near) <= 6 and all(2.6 <= r <= 7.0 for r in near)
        layouts.append(tuple(_positions(a, "chair")))
    assert len(set(layouts)) == 6  # re-arranged every flight


def test_a_scene_extends_a_preset_or_a_file_and_states_only_what_differs(tmp_path):
    from dataclasses import replace

    base = load_scene("urban_patio")
    (tmp_path / "grey.yaml").write_text(
        "extends: urban_patio\nname: grey\nground: {colour: [0.4, 0.4, 0.4]}\n"
    )
    (tmp_path / "sub").mkdir()
    # a file named by a path relative to the file that extends it, not to the working directory
    (tmp_path / "sub" / "windy.yaml").write_text(
        "extends: ../grey.yaml\nname: windy\nwind: {sigma: [0.5, 0.6]}\n"
    )
    grey = load_scene(tmp_path / "grey.yaml")
    assert grey == replace(base, name="grey", ground=replace(base.ground, colour=(0.4, 0.4, 0.4)))
    windy = load_scene(tmp_path / "sub" / "windy.yaml")
    assert windy == replace(grey, name="windy", wind=replace(grey.wind, sigma=(0.5, 0.6)))
    assert windy.groups == base.groups and windy.variants == base.variants


def test_a_scene_that_extends_itself_or_nothing_is_refused(tmp_path):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\nname: a\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\nname: b\n")
    with pytest.raises(
        ValueError, match=r"b.yaml: extends: .* got a cycle .*a.yaml -> .*b.yaml -> .*a.yaml"
    ):
        load_scene(tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text("extends: no_such_preset\nname: c\n")
    with pytest.raises(ValueError, match="c.yaml: extends: unknown environment 'no_such_preset'"):
        load_scene(tmp_path / "c.yaml")
