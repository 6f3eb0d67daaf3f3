import json

import numpy as np
import pytest

from flymimic.nn import NCP, AutoNCP, FullyConnected, Random, Wiring

ncps_wirings = pytest.importorskip("ncps.wirings")


def _same_matrices(ours, theirs):
    np.testing.assert_array_equal(ours.adjacency, theirs.adjacency_matrix)
    np.testing.assert_array_equal(ours.sensory_adjacency, theirs.sensory_adjacency_matrix)


@pytest.mark.parametrize(
    "make_ours, make_theirs",
    [
        (
            lambda: FullyConnected(7, 3, erev_init_seed=5),
            lambda: ncps_wirings.FullyConnected(7, 3, erev_init_seed=5),
        ),
        (
            lambda: FullyConnected(5, self_connections=False),
            lambda: ncps_wirings.FullyConnected(5, self_connections=False),
        ),
        (
            lambda: Random(9, 2, sparsity_level=0.6, random_seed=3),
            lambda: ncps_wirings.Random(9, 2, sparsity_level=0.6, random_seed=3),
        ),
        (
            lambda: NCP(18, 12, 4, 6, 4, 4, 6, seed=22224),
            lambda: ncps_wirings.NCP(18, 12, 4, 6, 4, 4, 6, seed=22224),
        ),
        (
            lambda: AutoNCP(20, 4, sparsity_level=0.3, seed=9),
            lambda: ncps_wirings.AutoNCP(20, 4, sparsity_level=0.3, seed=9),
        ),
    ],
)
def test_same_seed_gives_the_ncps_adjacency(make_ours, make_theirs):
    ours, theirs = make_ours(), make_theirs()
    ours.build(11)
    theirs.build(11)
    _same_matrices(ours, theirs)
    assert ours.output_dim == theirs.output_dim
    assert [ours.neurons_of_layer(i) for i in range(ours.num_layers)] == [
        list(theirs.get_neurons_of_layer(i)) for i in range(theirs.num_layers)
    ]


def test_thesis_ncp_synapse_counts():
    wiring = NCP(18, 12, 4, 6, 4, 4, 6, seed=22224)
    wiring.build(128)
    assert wiring.units == 34 and wiring.output_dim == 4
    assert wiring.sensory_synapse_count == 128 * 6  # every input fans out to 6 inter neurons
    assert wiring.synapse_count < 34 * 34 / 5  # sparse: ~100 of 1156


@pytest.mark.parametrize(
    "wiring", [FullyConnected(6, 2), Random(6, 3, 0.5), NCP(5, 4, 2, 2, 2, 3, 2), AutoNCP(12, 3)]
)
def test_wiring_round_trips_exactly_through_json(wiring):
    wiring.build(4)
    rebuilt = Wiring.from_dict(json.loads(json.dumps(wiring.to_dict())))
    assert rebuilt == wiring
    assert rebuilt.kind == wiring.kind
    assert rebuilt.num_layers == wiring.num_layers
    assert [rebuilt.neurons_of_layer(i) for i in range(rebuilt.num_layers)] == [
        wiring.neurons_of_layer(i) for i in range(wiring.num_layers)
    ]


def test_from_ncps_copies_matrices_and_layers():
    theirs = ncps_wirings.AutoNCP(15, 3, seed=4)
    theirs.build(6)
    _same_matrices(Wiring.from_ncps(theirs), theirs)


def test_bad_wirings_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="motor_fanin is 5 but there are only 4 command"):
        NCP(6, 4, 2, 2, 2, 2, 5)
    with pytest.raises(ValueError, match="sparsity_level"):
        Random(4, sparsity_level=1.0)
    with pytest.raises(ValueError, match="polarity"):
        FullyConnected(3).add_synapse(0, 1, 2)
    wiring = FullyConnected(3)
    wiring.build(2)
    with pytest.raises(ValueError, match="built for 2 inputs, asked for 5"):
        wiring.build(5)
    bad = wiring.to_dict()
    bad["adjacency"] = [[1, 0]]
    with pytest.raises(ValueError, match="adjacency has shape"):
        Wiring.from_dict(bad)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(
    inter=st.integers(2, 12),
    command=st.integers(2, 10),
    motor=st.integers(1, 5),
    inputs=st.integers(1, 20),
    seed=st.integers(0, 2**31 - 1),
    data=st.data(),
)
def test_any_ncp_matches_ncps_for_any_seed(inter, command, motor, inputs, seed, data):
    sensory_fanout = data.draw(st.integers(1, inter))
    inter_fanout = data.draw(st.integers(1, command))
    motor_fanin = data.draw(st.integers(1, command))
    recurrent = data.draw(st.integers(0, 2 * command))
    args = (inter, command, motor, sensory_fanout, inter_fanout, recurrent, motor_fanin)
    ours, theirs = NCP(*args, seed=seed), ncps_wirings.NCP(*args, seed=seed)
    ours.build(inputs)
    theirs.build(inputs)
    _same_matrices(ours, theirs)
    assert Wiring.from_dict(json.loads(json.dumps(ours.to_dict()))) == ours
