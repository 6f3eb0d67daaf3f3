"""The one interface every sequence model implements, and the registry that builds them by name.

Contract (``../shared/DESIGN.md``)::

    model = flymimic.nn.build(name, input_size=..., output_size=..., **hparams)
    y, state = model(x, state=None, timespans=None)   # x: [B, T, in] -> y: [B, T, out]
    y_t, state = model.step(x_t, state)               # x_t: [B, in] -> y_t: [B, out]
    state = model.initial_state(batch_size)           # explicit zero state

``timespans`` ([B, T], time between frames) is honoured per sample by the continuous-time
models and defaults to 1; discrete-time models (LSTM, GRU, TCN) ignore it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar

import torch
from torch import nn

from flymimic.common.config import ConfigError, from_dict
from flymimic.common.registry import Registry

State = torch.Tensor | tuple[torch.Tensor, ...]

MODELS: Registry[type[SequenceModel]] = Registry("sequence model")
"""The deterministic x -> y models of the zoo (``flymimic models`` lists them)."""


def register(name: str) -> Callable[[type[SequenceModel]], type[SequenceModel]]:
    """Class decorator: make a model buildable as ``build(name, ...)``."""

    def add(cls: type[SequenceModel]) -> type[SequenceModel]:
        MODELS.add(name, cls)
        cls.name = name
        return cls

    return add


def available() -> list[str]:
    """Names accepted by :func:`build`, in registration order."""
    return MODELS.names()


def model_class(name: str) -> type[SequenceModel]:
    return MODELS.get(name)


def build(name: str, input_size: int, output_size: int, **hparams: Any) -> SequenceModel:
    """Build the sequence model registered as ``name``.

    ``hparams`` are the fields of that model's ``Config`` dataclass; an unknown one is refused
    with the list of the allowed ones.
    """
    cls = model_class(name)
    config = cls.make_config(**hparams)
    return cls(int(input_size), int(output_size), config)


class HyperparameterError(ConfigError, TypeError):
    """A hyperparameter a model's ``Config`` does not have, or one of the wrong type; also a
    ``TypeError``, as an unknown keyword argument is."""


class SequenceModel(nn.Module):
    """Base class: input validation, default state handling and ``step`` in terms of ``forward``.

    Subclasses set ``Config`` (a dataclass of hyperparameters with the papers' defaults),
    implement ``initial_state`` and ``_forward`` and may override ``step`` with a faster
    single-step path (it must agree with ``forward``).
    """

    name: ClassVar[str] = ""
    continuous_time: ClassVar[bool] = False
    Config: ClassVar[type] = type(None)

    def __init__(self, input_size: int, output_size: int, config: Any):
        super().__init__()
        if input_size < 1 or output_size < 1:
            raise ValueError(
                f"{self.name}: input_size and output_size must be >= 1, "
                f"got {input_size} and {output_size}"
            )
        self.input_size = input_size
        self.output_size = output_size
        self.config = config

    # ----------------------------------------------------------------- configuration
    @classmethod
    def make_config(cls, **hparams: Any) -> Any:
        """The model's ``Config`` from ``hparams``, read like every configuration
        (:mod:`flymimic.common.config`): an unknown name or a value of the wrong type is refused."""
        try:
            return from_dict(cls.Config, hparams)
        except ConfigError as e:
            raise HyperparameterError(f"{cls.name} hyperparameter {e}") from None

    def hparams(self) -> dict[str, Any]:
        """The hyperparameters as plain JSON-able values (what a checkpoint stores)."""
        return dataclasses.asdict(self.config)

    # ----------------------------------------------------------------- training hooks
    def apply_weight_constraints(self) -> None:
        """Project the weights back into their allowed set after an optimiser step (LTC/NCP
        conductances >= 0 without the softplus); nothing for models without constraints."""

    def adapt(self, windows: Any) -> None:
        """Fit statistics the model keeps of its training data before the first step (a CNN
        head's pixel normalisation); nothing for models that keep none."""

    # ----------------------------------------------------------------- interface
    @property
    def state_is_pair(self) -> bool:
        """True when the state is (h, c): an LSTM, or a cell with an LSTM memory in front."""
        return getattr(self, "memory", None) is not None

    def zeros(
        self,
        *shape: int,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> torch.Tensor:
        """Zeros on the model's device and dtype unless told otherwise."""
        ref = next(self.parameters())
        return torch.zeros(*shape, device=device or ref.device, dtype=dtype or ref.dtype)

    def initial_state(
        self,
        batch_size: int,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> State:
        """Zeros [B, units], or a pair of them when ``state_is_pair``."""
        h = self.zeros(batch_size, self.units, device=device, dtype=dtype)
        return (h, torch.zeros_like(h)) if self.state_is_pair else h

    def _forward(
        self, x: torch.Tensor, state: State, timespans: torch.Tensor | None
    ) -> tuple[torch.Tensor, State]:
        raise NotImplementedError

    def forward(
        self,
        x: torch.Tensor,
        state: State | None = None,
        timespans: torch.Tensor | float | None = None,
    ) -> tuple[torch.Tensor, State]:
        """Run the model over a sequence.

        x: [B, T, input_size]; state: as from ``initial_state(B)`` or a previous call (None for
        zeros); timespans: [B, T] elapsed time per step and sample (None or a number for a
        constant). Returns y: [B, T, output_size] and the state after the last step.
        """
        self._check_input(x)
        batch, steps = x.shape[0], x.shape[1]
        if state is None:
            state = self.initial_state(batch, device=x.device, dtype=x.dtype)
        timespans = self._check_timespans(timespans, batch, steps, x)
        return self._forward(x, state, timespans)

    def step(
        self,
        x_t: torch.Tensor,
        state: State | None = None,
        timespan: torch.Tensor | float | None = None,
    ) -> tuple[torch.Tensor, State]:
        """One time step: x_t [B, input_size] -> y_t [B, output_size]; timespan [B] or a number."""
        self._check_step_input(x_t)
        if isinstance(timespan, torch.Tensor):
            timespan = timespan.reshape(-1, 1)
        y, state = self.forward(x_t.unsqueeze(1), state, timespan)
        return y[:, 0], state

    # ----------------------------------------------------------------- checks
    def _check_step_input(self, x_t: torch.Tensor) -> None:
        if x_t.dim() != 2 or x_t.shape[1] != self.input_size:
            raise ValueError(
                f"{self.name}.step: expected x_t of shape [B, {self.input_size}], "
                f"got {tuple(x_t.shape)}"
            )

    def _check_input(self, x: torch.Tensor) -> None:
        if x.dim() != 3 or x.shape[-1] != self.input_size:
            raise ValueError(
                f"{self.name}: expected input of shape [B, T, {self.input_size}], "
                f"got {tuple(x.shape)}"
            )

    def _check_timespans(
        self, timespans: torch.Tensor | float | None, batch: int, steps: int, x: torch.Tensor
    ) -> torch.Tensor | None:
        if timespans is None:
            return None
        if not isinstance(timespans, torch.Tensor):
            return torch.full((batch, steps), float(timespans), device=x.device, dtype=x.dtype)
        if timespans.shape == (batch, steps, 1):
            timespans = timespans[..., 0]
        if timespans.shape != (batch, steps):
            raise ValueError(
                f"{self.name}: expected timespans of shape [B, T] = [{batch}, {steps}], "
                f"got {tuple(timespans.shape)}"
            )
        return timespans.to(dtype=x.dtype, device=x.device)


def split_lstm_state(state: State, name: str) -> tuple[torch.Tensor, torch.Tensor]:
    if not isinstance(state, tuple) or len(state) != 2:
        raise ValueError(f"{name}: this model's state is a pair (h, c) of [B, units] tensors")
    return state[0], state[1]
