"""Wirings: which neuron feeds which, and with what polarity.

A wiring holds two signed adjacency matrices with entries in {-1, 0, +1}:
``adjacency[src, dest]`` between the ``units`` neurons and ``sensory_adjacency[src, dest]``
from the ``input_dim`` inputs to the neurons. The first ``output_dim`` neurons are the motor
neurons, whose states are the model's outputs.

Construction follows ``ncps.wirings`` call for call (same random generators, same order of
draws), so the same seed gives the same adjacency as ncps. Unlike ncps, ``to_dict`` stores the
matrices themselves and ``from_dict`` rebuilds the wiring exactly, whatever its type.

NCP layout (Lechner et al. 2020; thesis section 3.3): neuron ids are
``[0, motor) motor | [motor, motor + command) command | [.., units) inter``; sensory inputs
fan out to inter neurons, inter neurons to command neurons, command neurons are recurrently
connected among themselves and fan in to the motor neurons.
"""

from __future__ import annotations

from typing import Any

import numpy as np

FORMAT_VERSION = 1


class Wiring:
    """A built or unbuilt wiring. Subclasses add synapses in ``__init__`` and ``build``."""

    kind = "Wiring"

    def __init__(self, units: int, output_dim: int | None = None):
        if units < 1:
            raise ValueError(f"a wiring needs at least one neuron, got units={units}")
        self.units = int(units)
        self.output_dim = int(units if output_dim is None else output_dim)
        if not 1 <= self.output_dim <= self.units:
            raise ValueError(f"output_dim must be in [1, {units}], got {self.output_dim}")
        self.input_dim: int | None = None
        self.adjacency = np.zeros((units, units), dtype=np.int32)
        self.sensory_adjacency: np.ndarray | None = None

    # ------------------------------------------------------------------ structure
    @property
    def num_layers(self) -> int:
        return 1

    def neurons_of_layer(self, layer: int) -> list[int]:
        if layer != 0:
            raise ValueError(f"{self.kind} has one layer, asked for layer {layer}")
        return list(range(self.units))

    def is_built(self) -> bool:
        return self.input_dim is not None

    def build(self, input_dim: int) -> None:
        """Fix the number of inputs and draw the sensory synapses (once)."""
        if self.input_dim is not None:
            if self.input_dim != input_dim:
                raise ValueError(
                    f"wiring was built for {self.input_dim} inputs, asked for {input_dim}"
                )
            return
        self.input_dim = int(input_dim)
        self.sensory_adjacency = np.zeros((input_dim, self.units), dtype=np.int32)
        self._draw_on_build()

    def _draw_on_build(self) -> None:
        """Subclasses draw the synapses that depend on the input size here."""

    def add_synapse(self, src: int, dest: int, polarity: int) -> None:
        if not (0 <= src < self.units and 0 <= dest < self.units):
            raise ValueError(f"synapse {src}->{dest} outside a wiring of {self.units} neurons")
        if polarity not in (-1, 1):
            raise ValueError(f"synapse polarity must be -1 or +1, got {polarity}")
        self.adjacency[src, dest] = polarity

    def add_sensory_synapse(self, src: int, dest: int, polarity: int) -> None:
        if self.sensory_adjacency is None or self.input_dim is None:
            raise ValueError("sensory synapses can only be added after build(input_dim)")
        if not (0 <= src < self.input_dim and 0 <= dest < self.units):
            raise ValueError(
                f"sensory synapse {src}->{dest} outside {self.input_dim} inputs x "
                f"{self.units} neurons"
            )
        if polarity not in (-1, 1):
            raise ValueError(f"synapse polarity must be -1 or +1, got {polarity}")
        self.sensory_adjacency[src, dest] = polarity

    @property
    def synapse_count(self) -> int:
        return int(np.abs(self.adjacency).sum())

    @property
    def sensory_synapse_count(self) -> int:
        return 0 if self.sensory_adjacency is None else int(np.abs(self.sensory_adjacency).sum())

    def neuron_type(self, neuron: int) -> str:
        return "motor" if neuron < self.output_dim else "inter"

    # ------------------------------------------------------------------ serialisation
    def _layers(self) -> list[list[int]]:
        return [self.neurons_of_layer(i) for i in range(self.num_layers)]

    def to_dict(self) -> dict[str, Any]:
        """Everything needed to rebuild this exact wiring (matrices included), as JSON values."""
        return {
            "format_version": FORMAT_VERSION,
            "kind": self.kind,
            "units": self.units,
            "output_dim": self.output_dim,
            "input_dim": self.input_dim,
            "layers": self._layers(),
            "adjacency": self.adjacency.tolist(),
            "sensory_adjacency": None
            if self.sensory_adjacency is None
            else self.sensory_adjacency.tolist(),
        }

    @staticmethod
    def from_dict(data: dict[str, Any]) -> Wiring:
        """Rebuild a wiring written by :meth:`to_dict` (any kind, exactly)."""
        version = data.get("format_version")
        if version != FORMAT_VERSION:
            raise ValueError(f"wiring format_version {version!r} is not {FORMAT_VERSION}")
        wiring = StoredWiring(
            kind=data["kind"],
            units=data["units"],
            output_dim=data["output_dim"],
            layers=data["layers"],
        )
        wiring.adjacency = np.asarray(data["adjacency"], dtype=np.int32)
        if wiring.adjacency.shape != (wiring.units, wiring.units):
            raise ValueError(
                f"wiring adjacency has shape {wiring.adjacency.shape}, expected "
                f"({wiring.units}, {wiring.units})"
            )
        if data["sensory_adjacency"] is not None:
            wiring.input_dim = int(data["input_dim"])
            wiring.sensory_adjacency = np.asarray(data["sensory_adjacency"], dtype=np.int32)
            if wiring.sensory_adjacency.shape != (wiring.input_dim, wiring.units):
                raise ValueError(
                    f"wiring sensory_adjacency has shape {wiring.sensory_adjacency.shape}, "
                    f"expected ({wiring.input_dim}, {wiring.units})"
                )
        return wiring

    @staticmethod
    def from_ncps(wiring: Any) -> Wiring:
        """Copy a built ``ncps.wirings.Wiring`` (matrices and layers) into a flymimic wiring."""
        if wiring.input_dim is None:
            raise ValueError("the ncps wiring is not built; call wiring.build(input_dim) first")
        layers = [list(map(int, wiring.get_neurons_of_layer(i))) for i in range(wiring.num_layers)]
        stored = StoredWiring(
            kind=type(wiring).__name__,
            units=wiring.units,
            output_dim=wiring.output_dim,
            layers=layers,
        )
        stored.adjacency = np.asarray(wiring.adjacency_matrix, dtype=np.int32).copy()
        stored.input_dim = int(wiring.input_dim)
        stored.sensory_adjacency = np.asarray(
            wiring.sensory_adjacency_matrix, dtype=np.int32
        ).copy()
        return stored

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Wiring):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        return (
            f"{self.kind}(units={self.units}, output_dim={self.output_dim}, "
            f"input_dim={self.input_dim}, synapses={self.synapse_count}, "
            f"sensory_synapses={self.sensory_synapse_count})"
        )


class StoredWiring(Wiring):
    """A wiring rebuilt from its matrices; keeps the kind and layers it was saved with."""

    def __init__(self, kind: str, units: int, output_dim: int, layers: list[list[int]]):
        super().__init__(units, output_dim)
        self.kind = kind
        self._stored_layers = [list(map(int, layer)) for layer in layers]

    @property
    def num_layers(self) -> int:
        return len(self._stored_layers)

    def neurons_of_layer(self, layer: int) -> list[int]:
        return list(self._stored_layers[layer])

    def build(self, input_dim: int) -> None:
        if self.input_dim is None:
            raise ValueError("a stored wiring without sensory synapses cannot be rebuilt")
        super().build(input_dim)


class FullyConnected(Wiring):
    """Every neuron feeds every neuron (and every input every neuron); polarity +1 with p=2/3."""

    kind = "FullyConnected"

    def __init__(
        self,
        units: int,
        output_dim: int | None = None,
        erev_init_seed: int = 1111,
        self_connections: bool = True,
    ):
        super().__init__(units, output_dim)
        self.self_connections = self_connections
        self._rng = np.random.default_rng(erev_init_seed)
        for src in range(units):
            for dest in range(units):
                if src == dest and not self_connections:
                    continue
                self.add_synapse(src, dest, int(self._rng.choice([-1, 1, 1])))

    def _draw_on_build(self) -> None:
        assert self.input_dim is not None
        for src in range(self.input_dim):
            for dest in range(self.units):
                self.add_sensory_synapse(src, dest, int(self._rng.choice([-1, 1, 1])))


class Random(Wiring):
    """A random subset of synapses, keeping a fraction ``1 - sparsity_level`` of them."""

    kind = "Random"

    def __init__(
        self,
        units: int,
        output_dim: int | None = None,
        sparsity_level: float = 0.0,
        random_seed: int = 1111,
    ):
        super().__init__(units, output_dim)
        if not 0.0 <= sparsity_level < 1.0:
            raise ValueError(f"sparsity_level must be in [0, 1), got {sparsity_level}")
        self.sparsity_level = sparsity_level
        self._rng = np.random.default_rng(random_seed)
        count = int(np.round(units * units * (1 - sparsity_level)))
        pairs = [(s, d) for s in range(units) for d in range(units)]
        for src, dest in self._rng.choice(pairs, size=count, replace=False):
            self.add_synapse(int(src), int(dest), int(self._rng.choice([-1, 1, 1])))

    def _draw_on_build(self) -> None:
        assert self.input_dim is not None
        count = int(np.round(self.input_dim * self.units * (1 - self.sparsity_level)))
        pairs = [(s, d) for s in range(self.input_dim) for d in range(self.units)]
        for src, dest in self._rng.choice(pairs, size=count, replace=False):
            # ncps draws the polarity twice and keeps the second; we do the same so that
            # the same seed gives the same matrices.
            self.add_sensory_synapse(int(src), int(dest), int(self._rng.choice([-1, 1, 1])))
            self.add_sensory_synapse(int(src), int(dest), int(self._rng.choice([-1, 1, 1])))


class NCP(Wiring):
    """Neural circuit policy: sensory -> inter -> command (recurrent) -> motor.

    ``sensory_fanout``: synapses from each input to inter neurons; ``inter_fanout``: from each
    inter to command neurons; ``recurrent_command_synapses``: command-to-command synapses
    (self-connections allowed); ``motor_fanin``: command neurons feeding each motor neuron.
    Neurons left unreachable by the random draws are connected afterwards, as in ncps.
    """

    kind = "NCP"

    def __init__(
        self,
        inter_neurons: int,
        command_neurons: int,
        motor_neurons: int,
        sensory_fanout: int,
        inter_fanout: int,
        recurrent_command_synapses: int,
        motor_fanin: int,
        seed: int = 22222,
    ):
        super().__init__(inter_neurons + command_neurons + motor_neurons, motor_neurons)
        if motor_fanin > command_neurons:
            raise ValueError(
                f"motor_fanin is {motor_fanin} but there are only {command_neurons} command neurons"
            )
        if sensory_fanout > inter_neurons:
            raise ValueError(
                f"sensory_fanout is {sensory_fanout} but there are only {inter_neurons} "
                "inter neurons"
            )
        if inter_fanout > command_neurons:
            raise ValueError(
                f"inter_fanout is {inter_fanout} but there are only {command_neurons} "
                "command neurons"
            )
        self.sensory_fanout = sensory_fanout
        self.inter_fanout = inter_fanout
        self.recurrent_command_synapses = recurrent_command_synapses
        self.motor_fanin = motor_fanin
        self.seed = seed
        # ncps uses the legacy RandomState here (FullyConnected/Random use default_rng).
        self._rng = np.random.RandomState(seed)
        self.motor = list(range(0, motor_neurons))
        self.command = list(range(motor_neurons, motor_neurons + command_neurons))
        self.inter = list(range(motor_neurons + command_neurons, self.units))

    @property
    def num_layers(self) -> int:
        return 3

    def neurons_of_layer(self, layer: int) -> list[int]:
        layers = (self.inter, self.command, self.motor)
        if not 0 <= layer < 3:
            raise ValueError(f"NCP has layers 0 (inter), 1 (command), 2 (motor); got {layer}")
        return list(layers[layer])

    def neuron_type(self, neuron: int) -> str:
        if neuron < len(self.motor):
            return "motor"
        return "command" if neuron < len(self.motor) + len(self.command) else "inter"

    def _polarity(self) -> int:
        return int(self._rng.choice([-1, 1]))

    def _draw_on_build(self) -> None:
        assert self.input_dim is not None
        sensory = list(range(self.input_dim))
        # The draws below must stay in ncps's order: sensory, inter, recurrent command, motor.
        unreachable = list(self.inter)
        for src in sensory:
            for dest in self._rng.choice(self.inter, size=self.sensory_fanout, replace=False):
                if dest in unreachable:
                    unreachable.remove(dest)
                self.add_sensory_synapse(src, int(dest), self._polarity())
        fanin = int(self.input_dim * self.sensory_fanout / len(self.inter))
        fanin = int(np.clip(fanin, 1, self.input_dim))
        for dest in unreachable:
            for src in self._rng.choice(sensory, size=fanin, replace=False):
                self.add_sensory_synapse(int(src), dest, self._polarity())

        unreachable = list(self.command)
        for src in self.inter:
            for dest in self._rng.choice(self.command, size=self.inter_fanout, replace=False):
                if dest in unreachable:
                    unreachable.remove(dest)
                self.add_synapse(src, int(dest), self._polarity())
        fanin = int(len(self.inter) * self.inter_fanout / len(self.command))
        fanin = int(np.clip(fanin, 1, len(self.command)))
        for dest in unreachable:
            for src in self._rng.choice(self.inter, size=fanin, replace=False):
                self.add_synapse(int(src), dest, self._polarity())

        for _ in range(self.recurrent_command_synapses):
            src = int(self._rng.choice(self.command))
            dest = int(self._rng.choice(self.command))
            self.add_synapse(src, dest, self._polarity())

        unreachable = list(self.command)
        for dest in self.motor:
            for src in self._rng.choice(self.command, size=self.motor_fanin, replace=False):
                if src in unreachable:
                    unreachable.remove(src)
                self.add_synapse(int(src), dest, self._polarity())
        fanout = int(len(self.motor) * self.motor_fanin / len(self.command))
        fanout = int(np.clip(fanout, 1, len(self.motor)))
        for src in unreachable:
            for dest in self._rng.choice(self.motor, size=fanout, replace=False):
                self.add_synapse(src, int(dest), self._polarity())


class AutoNCP(NCP):
    """An NCP from just the number of neurons, outputs and a sparsity level (ncps's rules)."""

    kind = "AutoNCP"

    def __init__(
        self, units: int, output_size: int, sparsity_level: float = 0.5, seed: int = 22222
    ):
        if output_size >= units - 2:
            raise ValueError(
                f"output_size must be less than units - 2 (got {units} units, "
                f"{output_size} outputs)"
            )
        if not 0.1 <= sparsity_level <= 1.0:
            raise ValueError(f"sparsity_level must be in [0.1, 1.0], got {sparsity_level}")
        density = 1.0 - sparsity_level
        inter_and_command = units - output_size
        command = max(int(0.4 * inter_and_command), 1)
        inter = inter_and_command - command
        super().__init__(
            inter_neurons=inter,
            command_neurons=command,
            motor_neurons=output_size,
            sensory_fanout=max(int(inter * density), 1),
            inter_fanout=max(int(command * density), 1),
            recurrent_command_synapses=max(int(command * density * 2), 1),
            motor_fanin=max(int(command * density), 1),
            seed=seed,
        )
