"""A CfC layer over a whole sequence as one autograd node, with a hand-derived backward.

Forward per step (``nn/cfc.py`` has the model): z_0 = pre_t + h W_rec^T; with a backbone
a_1 = act(z_0) m_1, a_l = act(a_{l-1} W_l^T + b_l) m_l (m: dropout masks), q = a_L W_q^T + b_q;
without one q = z_0. The heads q = (q1 | q2 | q3 | q4) give

    default:  h' = f1 + g (f2 - f1),   f = tanh(q1), tanh(q2),  g = sigmoid(q3 t + q4)
    no_gate:  h' = f1 + g f2
    pure:     h' = A - A e q1,         e = exp(-t (|w_tau| + |q1|))

and the backward is, with G = dL/dh',

    default:  dq1 = G (1 - g)(1 - f1^2),  dq2 = G g (1 - f2^2),  dq4 = G (f2 - f1) g (1 - g),
              dq3 = t dq4
    no_gate:  dq1 = G (1 - f1^2),  dq2 = G g (1 - f2^2),  dq4 = G f2 g (1 - g),  dq3 = t dq4
    pure:     dq1 = -G A e (1 - t |q1|),  dA = G (1 - e q1),  dw_tau = G A q1 e t sign(w_tau)

then back through the backbone (da_{l-1} = (da_l m_l act'(z_l)) W_l) to dz_0 and dh = dz_0 W_rec.

Why: autograd's per-node bookkeeping on 64 steps of small matmuls dominates a CfC's training
step. Here the forward keeps no graph; the backward runs only the three per-step matmuls that
the recurrence needs (dq W_q, dz W_l, dz_0 W_rec) and computes every weight gradient as one
large matmul over all T x B rows at the end.
"""

from __future__ import annotations

import math

import torch


def activation(name: str, z: torch.Tensor) -> torch.Tensor:
    if name == "lecun_tanh":
        return 1.7159 * torch.tanh(0.666 * z)
    if name == "silu":
        return torch.nn.functional.silu(z)
    if name == "relu":
        return torch.relu(z)
    if name == "tanh":
        return torch.tanh(z)
    if name == "gelu":
        return torch.nn.functional.gelu(z)
    raise ValueError(f"unknown activation {name!r}")


def activation_grad(name: str, z: torch.Tensor) -> torch.Tensor:
    """d act / dz at z."""
    if name == "lecun_tanh":
        return 1.7159 * 0.666 * (1 - torch.tanh(0.666 * z).square())
    if name == "silu":
        s = torch.sigmoid(z)
        return s * (1 + z * (1 - s))
    if name == "relu":
        return (z > 0).to(z.dtype)
    if name == "tanh":
        return 1 - torch.tanh(z).square()
    if name == "gelu":  # exact (erf) GELU: Phi(z) + z phi(z)
        return 0.5 * (1 + torch.erf(z / math.sqrt(2))) + z * torch.exp(-0.5 * z * z) / math.sqrt(
            2 * math.pi
        )
    raise ValueError(f"unknown activation {name!r}")


def heads_forward(mode: str, q: torch.Tensor, t: torch.Tensor, a_pure, w_tau) -> torch.Tensor:
    n = q.shape[1] // (1 if mode == "pure" else 4)
    if mode == "pure":
        return a_pure - a_pure * torch.exp(-t * (w_tau.abs() + q.abs())) * q
    f = torch.tanh(q[:, : 2 * n])
    gate = torch.sigmoid(torch.addcmul(q[:, 3 * n :], q[:, 2 * n : 3 * n], t))
    if mode == "no_gate":
        return torch.addcmul(f[:, :n], gate, f[:, n:])
    return torch.lerp(f[:, :n], f[:, n:], gate)


def cfc_unroll(spec, pre, h0, ts, w_rec, w_heads, b_heads, a_pure, w_tau, hidden, record=False):
    """The forward loop; returns hs [T + 1, B, H] (h0 first) and, with ``record``, the
    pre-activations, layer inputs, dropout masks and head outputs the backward needs."""
    mode, act, p_drop, training = spec
    steps = pre.shape[0]
    backbone = w_heads is not None
    layers = [(hidden[i], hidden[i + 1]) for i in range(0, len(hidden), 2)]
    drop = training and p_drop > 0 and backbone
    n_maps = 1 + len(layers) if backbone else 0
    z_pre = [torch.empty_like(pre) for _ in range(n_maps)] if record else []
    a_in = [torch.empty_like(pre) for _ in range(n_maps)] if record else []  # inputs of W_l, W_q
    masks = (
        [torch.empty_like(pre).bernoulli_(1 - p_drop).div_(1 - p_drop) for _ in range(n_maps)]
        if drop
        else None
    )
    qs = pre.new_empty(steps, pre.shape[1], (w_heads if backbone else w_rec).shape[0]) if record else None
    hs = h0.new_empty(steps + 1, *h0.shape)
    hs[0] = h0
    h = h0
    for t in range(steps):
        z = torch.addmm(pre[t], h, w_rec.t())
        if backbone:
            for i in range(n_maps):
                if record:
                    z_pre[i][t] = z
                a = activation(act, z)
                if drop:
                    a = a.mul_(masks[i][t])
                if record:
                    a_in[i][t] = a
                w, b = layers[i] if i < len(layers) else (w_heads, b_heads)
                z = torch.addmm(b, a, w.t())
        if record:
            qs[t] = z
        h = heads_forward(mode, z, ts[t], a_pure, w_tau)
        hs[t + 1] = h
    return hs, (z_pre, a_in, masks, qs)


class CfCSequence(torch.autograd.Function):
    """H = CfCSequence.apply(spec, pre, h0, ts, w_rec, w_heads, b_heads, A, w_tau, *hidden).

    spec = (mode, activation, dropout p, training); pre: [T, B, F] (input half of the first
    map, bias included); h0: [B, H]; ts: [T, B, 1]; w_rec: [F, H]; w_heads/b_heads: the head
    map (None without a backbone); A, w_tau: [1, H] in pure mode (else None); hidden: weight,
    bias, weight, bias, ... of backbone layers 2..L. Returns H: [T, B, H].
    """

    @staticmethod
    def forward(ctx, spec, pre, h0, ts, w_rec, w_heads, b_heads, a_pure, w_tau, *hidden):
        hs, record = cfc_unroll(
            spec, pre, h0, ts, w_rec, w_heads, b_heads, a_pure, w_tau, hidden, record=True
        )
        ctx.spec = spec
        ctx.n_layers = len(hidden) // 2
        z_pre, a_in, masks, qs = record
        ctx.save_for_backward(
            ts, hs, qs, w_rec, w_heads, a_pure, w_tau, *hidden, *z_pre, *a_in, *(masks or [])
        )
        return hs[1:].clone()

    @staticmethod
    def backward(ctx, grad_h):
        mode, act, p_drop, training = ctx.spec
        saved = list(ctx.saved_tensors)
        ts, hs, qs, w_rec, w_heads, a_pure, w_tau = saved[:7]
        rest = saved[7:]
        n_layers = ctx.n_layers
        hidden = rest[: 2 * n_layers]
        rest = rest[2 * n_layers :]
        backbone = w_heads is not None
        n_maps = 1 + n_layers if backbone else 0
        z_pre, a_in, masks = rest[:n_maps], rest[n_maps : 2 * n_maps], rest[2 * n_maps :]
        drop = len(masks) > 0
        weights = [hidden[2 * i] for i in range(n_layers)] + ([w_heads] if backbone else [])
        steps, batch, n = grad_h.shape
        dq_all = torch.empty_like(qs)
        dz_all = [torch.empty_like(z) for z in z_pre]  # grads of the pre-activations
        d_a_pure = torch.zeros_like(grad_h[0]) if mode == "pure" else None
        d_w_tau = torch.zeros_like(grad_h[0]) if mode == "pure" else None
        carry = torch.zeros_like(grad_h[0])
        for t in range(steps - 1, -1, -1):
            g = grad_h[t] + carry
            q, tt = qs[t], ts[t]
            if mode == "pure":
                e = torch.exp(-tt * (w_tau.abs() + q.abs()))
                dq = -g * a_pure * e * (1 - tt * q.abs())
                d_a_pure += g * (1 - e * q)
                d_w_tau += g * a_pure * q * e * tt * torch.sign(w_tau)
            else:
                f = torch.tanh(q[:, : 2 * n])
                f1, f2 = f[:, :n], f[:, n:]
                gate = torch.sigmoid(torch.addcmul(q[:, 3 * n :], q[:, 2 * n : 3 * n], tt))
                if mode == "no_gate":
                    dq1 = g * (1 - f1 * f1)
                    d_gate = g * f2
                else:
                    dq1 = g * (1 - gate) * (1 - f1 * f1)
                    d_gate = g * (f2 - f1)
                dq2 = g * gate * (1 - f2 * f2)
                dq4 = d_gate * gate * (1 - gate)
                dq = torch.cat([dq1, dq2, dq4 * tt, dq4], 1)
            dq_all[t] = dq
            dz = dq
            for i in range(n_maps - 1, -1, -1):
                da = dz @ weights[i]
                if drop:
                    da = da.mul_(masks[i][t])
                dz = da.mul_(activation_grad(act, z_pre[i][t]))
                dz_all[i][t] = dz
            carry = dz @ w_rec
        rows = steps * batch

        def outer(grad: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
            return grad.reshape(rows, -1).t() @ inputs.reshape(rows, -1)

        d_pre = dz_all[0] if backbone else dq_all
        d_w_rec = outer(d_pre, hs[:-1])
        d_hidden = []
        for i in range(n_layers):  # W_l (i + 2) reads a_in[i], its grad is dz_all[i + 1]
            d_hidden += [outer(dz_all[i + 1], a_in[i]), dz_all[i + 1].sum((0, 1))]
        d_w_heads = outer(dq_all, a_in[-1]) if backbone else None
        d_b_heads = dq_all.sum((0, 1)) if backbone else None
        if mode == "pure":
            d_a_pure = d_a_pure.sum(0, keepdim=True)
            d_w_tau = d_w_tau.sum(0, keepdim=True)
        return (
            None,
            d_pre,
            carry,
            None,
            d_w_rec,
            d_w_heads,
            d_b_heads,
            d_a_pure,
            d_w_tau,
            *d_hidden,
        )
