"""Liquid time-constant networks (Hasani et al. 2021): ``ltc`` (fully connected) and ``ncp``.

The LTC neuron j obeys (thesis eq. 3.4 / 3.6)

    cm_j dv_j/dt = g_j (v_leak_j - v_j) + sum_i w_ij sigmoid(sigma_ij (v_i - mu_ij)) (E_ij - v_j)

summed over the neurons *and* the inputs i that synapse onto j. Over one time step of length
dt the fused semi-implicit solver (the ncps solver) takes ``ode_unfolds`` = K sub-steps of
dt / K, each

    v_j <- (cm_j/(dt/K) v_j + g_j v_leak_j + sum_i w_ij s_ij E_ij)
           / (cm_j/(dt/K) + g_j + sum_i w_ij s_ij + eps).

Code names: ``gleak`` = g, ``vleak`` = v_leak, ``cm`` = cm, ``w``/``sigma``/``mu``/``erev`` =
w/sigma/mu/E between neurons, ``sensory_*`` the same from the inputs. w, g and cm are kept
positive by a softplus (``implicit_param_constraints``, the ncps LTC default) or, if that is
off, by clipping after each optimiser step (:meth:`LTC.apply_weight_constraints`). Inputs are
mapped affinely (``input_w``, ``input_b``) and the motor neurons (the first ``output_size``)
affinely to the outputs (``output_w``, ``output_b``; ``output_w`` starts at ``output_scale``,
ncps's 1 by default: a motor state is a convex mix of v_leak and the reversal potentials, so
in about (-1, 1), and the outputs start within output_b +- output_scale). Absent synapses are
masked by the wiring's adjacency.

Differences from ncps, on purpose: ``timespans`` of shape [B, T] are applied per sample (ncps
broadcasts them across neurons for batch > 1), in units of ``time_unit`` seconds (dt above is
timespan / time_unit; ncps: 1); the recurrence is one
autograd node with a hand-derived backward (``nn/ltc_fused.py``) unless ``fused=False``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from flymimic.nn.base import SequenceModel, State, register, split_lstm_state
from flymimic.nn.inference_cache import InferenceCache
from flymimic.nn.ltc_fused import (
    DenseSynapseSums,
    LTCRecurrence,
    SparseLTCRecurrence,
    dense_synapse_sums,
    dense_unfolds,
    sparse_unfolds,
)
from flymimic.nn.mixed_memory import MemoryCell
from flymimic.nn.readout import check_output_scale
from flymimic.nn.wirings import NCP, FullyConnected, Wiring

# initial ranges of ncps.torch.LTCCell
_INIT_RANGES = {
    "gleak": (0.001, 1.0),
    "vleak": (-0.2, 0.2),
    "cm": (0.4, 0.6),
    "w": (0.001, 1.0),
    "sigma": (3.0, 8.0),
    "mu": (0.3, 0.8),
    "sensory_w": (0.001, 1.0),
    "sensory_sigma": (3.0, 8.0),
    "sensory_mu": (0.3, 0.8),
}
_MAPPINGS = ("affine", "linear", "none")
# the sensory synapse tensor [rows, I, N] is built in chunks of at most this many elements:
# 1 MB blocks stay in cache and avoid the page faults of large fresh allocations (2x here)
_SENSORY_CHUNK = 1 << 18
# below this fraction of present synapses the input synapses are computed as an edge list
_SPARSE_BELOW = 0.5


@dataclass
class LTCSolverConfig:
    ode_unfolds: int = 6  # ncps default
    input_mapping: str = "affine"  # affine | linear | none
    output_mapping: str = "affine"  # affine | linear | none
    epsilon: float = 1e-8
    implicit_param_constraints: bool = True  # softplus on w, gleak, cm (ncps LTC default)
    mixed_memory: bool = False  # an LSTM memory cell in front of each step
    forget_bias: float = 1.0  # of the mixed-memory LSTM (ncps: 1.0)
    fused: bool = True  # hand-derived backward; False = plain autograd (allows double backward)
    wiring: dict[str, Any] | None = None  # a serialised wiring; overrides the construction
    # output_w's initial value (ncps: 1). The motor states lie in about (-1, 1), so a fresh
    # model's outputs reach about output_b +- output_scale: targets wider than that need a
    # larger scale (or output_w to grow in training)
    output_scale: float = 1.0
    # seconds per unit of the ODE's time: a step of timespan t integrates t / time_unit units.
    # The initial ranges (cm, gleak, w) give time constants of about one unit, ncps's step
    # when no timespans are given; timespans in seconds at 10 Hz with time_unit 1 make every
    # neuron ten times slower than that (0.1: one unit per frame)
    time_unit: float = 1.0


@dataclass
class LTCConfig(LTCSolverConfig):
    units: int = 69  # Table 4.1 (f)
    erev_init_seed: int = 1111  # ncps FullyConnected default


@dataclass
class NCPConfig(LTCSolverConfig):
    inter_neurons: int = 18  # Table 4.1 (a)
    command_neurons: int = 12  # Table 4.1 (a)
    sensory_fanout: int = 6  # Table 4.1 (a)
    inter_fanout: int = 4  # thesis NCP
    recurrent_command_synapses: int = 4  # Table 4.1 (a)
    motor_fanin: int = 6  # Table 4.1 (a)
    seed: int = 22224  # Table 4.1 (a), connection seed


def _positive(x: torch.Tensor, softplus: bool) -> torch.Tensor:
    return nn.functional.softplus(x) if softplus else x


@register("ltc")
class LTC(SequenceModel):
    """Fully connected LTC; the motor neurons are the first ``output_size`` units."""

    Config = LTCConfig
    continuous_time = True

    def __init__(self, input_size: int, output_size: int, config: LTCSolverConfig):
        super().__init__(input_size, output_size, config)
        if config.input_mapping not in _MAPPINGS or config.output_mapping not in _MAPPINGS:
            raise ValueError(
                f"{self.name}: input_mapping/output_mapping must be one of {_MAPPINGS}, got "
                f"{config.input_mapping!r}/{config.output_mapping!r}"
            )
        if config.ode_unfolds < 1:
            raise ValueError(f"{self.name}: ode_unfolds must be >= 1, got {config.ode_unfolds}")
        check_output_scale(self.name, config.output_mapping, config.output_scale)
        if not config.time_unit > 0:
            raise ValueError(f"{self.name}: time_unit must be > 0, got {config.time_unit}")
        wiring = Wiring.from_dict(config.wiring) if config.wiring else self._make_wiring()
        wiring.build(input_size)
        if wiring.output_dim != output_size:
            raise ValueError(
                f"{self.name}: the wiring has {wiring.output_dim} motor neurons but "
                f"output_size is {output_size}"
            )
        self.wiring = wiring
        self.units = wiring.units
        self._allocate_parameters()
        self.memory = (
            MemoryCell(input_size, self.units, config.forget_bias) if config.mixed_memory else None
        )
        self._cache = InferenceCache()

    def _make_wiring(self) -> Wiring:
        c = self.config
        if self.output_size > c.units:
            raise ValueError(f"ltc: output_size {self.output_size} > units {c.units}")
        return FullyConnected(c.units, self.output_size, erev_init_seed=c.erev_init_seed)

    def _allocate_parameters(self) -> None:
        n, i, m = self.units, self.input_size, self.output_size

        def uniform(shape: tuple[int, ...], key: str) -> nn.Parameter:
            low, high = _INIT_RANGES[key]
            return nn.Parameter(torch.rand(*shape) * (high - low) + low)

        self.gleak = uniform((n,), "gleak")
        self.vleak = uniform((n,), "vleak")
        self.cm = uniform((n,), "cm")
        self.sigma = uniform((n, n), "sigma")
        self.mu = uniform((n, n), "mu")
        self.w = uniform((n, n), "w")
        self.erev = nn.Parameter(torch.tensor(self.wiring.adjacency, dtype=torch.float32))
        self.sensory_sigma = uniform((i, n), "sensory_sigma")
        self.sensory_mu = uniform((i, n), "sensory_mu")
        self.sensory_w = uniform((i, n), "sensory_w")
        self.sensory_erev = nn.Parameter(
            torch.tensor(self.wiring.sensory_adjacency, dtype=torch.float32)
        )
        self.register_buffer(
            "sparsity_mask", torch.tensor(np.abs(self.wiring.adjacency), dtype=torch.float32)
        )
        self.register_buffer(
            "sensory_sparsity_mask",
            torch.tensor(np.abs(self.wiring.sensory_adjacency), dtype=torch.float32),
        )
        # index buffers move with the module; they are derived from the wiring, not saved
        self.sparse_sensory = self.wiring.sensory_synapse_count < _SPARSE_BELOW * i * n
        if self.sparse_sensory:
            src, dst = np.nonzero(self.wiring.sensory_adjacency)
            self.register_buffer("sensory_src", torch.as_tensor(src), persistent=False)
            self.register_buffer("sensory_dst", torch.as_tensor(dst), persistent=False)
        self.sparse_recurrent = self.wiring.synapse_count < _SPARSE_BELOW * n * n
        if self.sparse_recurrent:
            src, dst = np.nonzero(self.wiring.adjacency)
            self.register_buffer("synapse_src", torch.as_tensor(src), persistent=False)
            self.register_buffer("synapse_dst", torch.as_tensor(dst), persistent=False)
        c = self.config
        self.input_w = nn.Parameter(torch.ones(i)) if c.input_mapping != "none" else None
        self.input_b = nn.Parameter(torch.zeros(i)) if c.input_mapping == "affine" else None
        self.output_w = (
            nn.Parameter(torch.full((m,), float(c.output_scale)))
            if c.output_mapping != "none"
            else None
        )
        self.output_b = nn.Parameter(torch.zeros(m)) if c.output_mapping == "affine" else None

    def hparams(self) -> dict[str, Any]:
        hp = super().hparams()
        hp["wiring"] = self.wiring.to_dict()
        return hp

    # ------------------------------------------------------------------ interface
    @torch.no_grad()
    def apply_weight_constraints(self) -> None:
        """Clip w, sensory_w, cm and gleak at 0 (only needed without the softplus)."""
        if not self.config.implicit_param_constraints:
            for p in (self.w, self.sensory_w, self.cm, self.gleak):
                p.clamp_(min=0.0)

    def _forward(self, x, state, timespans):
        c = self.config
        p = self._cache.get(
            self._derived_tensors,
            *(self.gleak, self.vleak, self.cm, self.w, self.sigma, self.mu, self.erev),
            *(self.sensory_w, self.sensory_sigma, self.sensory_mu, self.sensory_erev),
            *(self.sparsity_mask, self.sensory_sparsity_mask),
        )
        u = x
        if self.input_w is not None:
            u = u * self.input_w
        if self.input_b is not None:
            u = u + self.input_b
        num_s, den_s = self._sensory_terms(u, p)
        # [B, T, 1] in units of the ODE's time
        dt = 1.0 if timespans is None else timespans.unsqueeze(-1) / c.time_unit
        cm_t = (p["cm"] / (dt / c.ode_unfolds)).expand_as(num_s)
        if self.memory is None:
            v = self._recurrence(num_s, den_s, cm_t, state, p)
            new_state: State = v[:, -1]
        else:
            h, cell = split_lstm_state(state, self.name)
            outs = []
            for t in range(x.shape[1]):
                h, cell = self.memory(x[:, t], (h, cell))
                sl = slice(t, t + 1)
                h = self._recurrence(num_s[:, sl], den_s[:, sl], cm_t[:, sl], h, p)[:, 0]
                outs.append(h)
            v = torch.stack(outs, 1)
            new_state = (h, cell)
        y = v[..., : self.output_size]
        if self.output_w is not None:
            y = y * self.output_w
        if self.output_b is not None:
            y = y + self.output_b
        return y, new_state

    # ------------------------------------------------------------------ pieces
    def _derived_tensors(self) -> dict[str, torch.Tensor]:
        """Positive, masked and (for sparse wirings) per-synapse parameter tensors."""
        softplus = self.config.implicit_param_constraints
        gleak = _positive(self.gleak, softplus)
        w = _positive(self.w, softplus) * self.sparsity_mask
        p = {
            "cm": _positive(self.cm, softplus),
            "gleak": gleak,
            "a": gleak * self.vleak,
            "w": w,
            "we": w * self.erev,
        }
        if self.sparse_recurrent:
            src, dst = self.synapse_src, self.synapse_dst
            for key, dense in (("w", w), ("we", p["we"]), ("sigma", self.sigma), ("mu", self.mu)):
                p[key + "_e"] = dense[src, dst]
        ws = _positive(self.sensory_w, softplus) * self.sensory_sparsity_mask  # [I, N]
        if self.sparse_sensory:
            src, dst = self.sensory_src, self.sensory_dst
            sigma = self.sensory_sigma[src, dst]
            onehot = nn.functional.one_hot(dst, self.units).to(ws.dtype)
            w_e = ws[src, dst]
            p["s_sigma"] = sigma
            p["s_neg_sigma_mu"] = -(sigma * self.sensory_mu[src, dst])
            # [E, 2N]: the sums over incoming synapses as one matmul
            p["s_fan_in"] = torch.cat(
                [
                    onehot * (w_e * self.sensory_erev[src, dst]).unsqueeze(1),
                    onehot * w_e.unsqueeze(1),
                ],
                1,
            )
        else:
            p["s_w"] = ws
            p["s_we"] = ws * self.sensory_erev
        return p

    def _sensory_terms(self, u: torch.Tensor, p: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Input synapses for all steps at once: (sum_i w s E, sum_i w s), each [B, T, N].

        Sparse wirings (the NCP keeps 768 of 128 x 34 sensory synapses) work on the list of
        present synapses, dense ones on cache-sized [rows, I, N] blocks (``DenseSynapseSums``).
        """
        batch, steps, n_in = u.shape
        rows = u.reshape(batch * steps, n_in)
        if self.sparse_sensory:
            x = rows.index_select(1, self.sensory_src)
            s = torch.addcmul(p["s_neg_sigma_mu"], p["s_sigma"], x).sigmoid()
            r = (s @ p["s_fan_in"]).reshape(batch, steps, 2 * self.units)
            return r[..., : self.units], r[..., self.units :]
        chunk = max(1, _SENSORY_CHUNK // (self.units * n_in))
        args = (rows, p["s_w"], p["s_we"], self.sensory_sigma, self.sensory_mu, chunk)
        if torch.is_grad_enabled():
            num, den = DenseSynapseSums.apply(*args)
        else:
            num, den = dense_synapse_sums(*args)
        return num.reshape(batch, steps, self.units), den.reshape(batch, steps, self.units)

    def _recurrence(self, num_s, den_s, cm_t, v0, p) -> torch.Tensor:
        """States after each step, [B, T, N], from the sensory terms and cm_t ([B, T, N])."""
        c = self.config
        if c.fused:
            args = (num_s.transpose(0, 1), den_s.transpose(0, 1), cm_t.transpose(0, 1), v0)
            if self.sparse_recurrent:
                edges = (
                    p["w_e"],
                    p["we_e"],
                    p["sigma_e"],
                    p["mu_e"],
                    self.synapse_src,
                    self.synapse_dst,
                )
                if torch.is_grad_enabled():
                    v = SparseLTCRecurrence.apply(
                        *args, p["gleak"], p["a"], *edges, c.ode_unfolds, c.epsilon
                    )
                else:
                    v = sparse_unfolds(*args, p["gleak"], p["a"], *edges, c.ode_unfolds, c.epsilon)[
                        0
                    ]
            else:
                dense = (p["w"], p["we"], self.sigma, self.mu)
                if torch.is_grad_enabled():
                    v = LTCRecurrence.apply(
                        *args, p["gleak"], p["a"], *dense, c.ode_unfolds, c.epsilon
                    )
                else:
                    v = dense_unfolds(*args, p["gleak"], p["a"], *dense, c.ode_unfolds, c.epsilon)[
                        0
                    ]
            return v.transpose(0, 1)
        outs = []
        v = v0
        for t in range(num_s.shape[1]):
            for _ in range(c.ode_unfolds):
                s = torch.sigmoid(self.sigma * (v.unsqueeze(-1) - self.mu))  # [B, N_i, N_j]
                num = cm_t[:, t] * v + p["a"] + (s * p["we"]).sum(1) + num_s[:, t]
                den = cm_t[:, t] + p["gleak"] + (s * p["w"]).sum(1) + den_s[:, t]
                v = num / (den + c.epsilon)
            outs.append(v)
        return torch.stack(outs, 1)


@register("ncp")
class NCPLTC(LTC):
    """LTC on a neural circuit policy wiring (the thesis's NCP: 18 inter, 12 command, 4 motor)."""

    Config = NCPConfig

    def _make_wiring(self) -> Wiring:
        c = self.config
        return NCP(
            inter_neurons=c.inter_neurons,
            command_neurons=c.command_neurons,
            motor_neurons=self.output_size,
            sensory_fanout=c.sensory_fanout,
            inter_fanout=c.inter_fanout,
            recurrent_command_synapses=c.recurrent_command_synapses,
            motor_fanin=c.motor_fanin,
            seed=c.seed,
        )
