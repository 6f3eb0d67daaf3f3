"""Task-agnostic sequence models, selected by name.

model = flymimic.nn.build("cfc", input_size=128, output_size=4, units=64)
y, state = model(x)                     # x: [B, T, 128] -> y: [B, T, 4]
y_t, state = model.step(x_t, state)     # one step for closed-loop control
"""

from flymimic.nn import cfc, ctrnn, gruode, ltc, rnn, stochastic_rnn, tcn, vrnn  # noqa: F401  (registers the models)
from flymimic.nn.base import SequenceModel, State, available, build, model_class
from flymimic.nn.interop import from_ncps
from flymimic.nn.policies import available_policies, build_any, build_policy  # noqa: F401
from flymimic.nn.wirings import NCP, AutoNCP, FullyConnected, Random, Wiring

__all__ = [
    "AutoNCP",
    "FullyConnected",
    "NCP",
    "Random",
    "SequenceModel",
    "State",
    "Wiring",
    "available",
    "build",
    "from_ncps",
    "model_class",
]
