r"""The forward algorithm for a switching model with input-dependent transitions.

A discrete mode a_t in {1..K} evolves as a Markov chain whose transition probabilities may
depend on the perception at t; each step emits y_t given (a_t, x_t). Summing the modes out
gives the exact log-likelihood

    log p(y_{1:T} | x_{1:T}) = log Σ_{a_{1:T}} p(a_1|x_1) Π_{t>1} p(a_t|a_{t-1},x_t)
                                              Π_t p(y_t|a_t,x_t)

by the recursion, in log space for stability,

    α_1(k) = log p(a_1=k|x_1) + log p(y_1|k,x_1)
    α_t(k) = logsumexp_j [α_{t-1}(j) + log p(a_t=k|a_{t-1}=j,x_t)] + log p(y_t|k,x_t)
    log p  = logsumexp_k α_T(k)

An unobserved step (e.g. one where the wall clipped the motion) contributes log p(y_t|.) = 0,
which marginalises its y_t exactly while the mode chain still advances.
"""

from __future__ import annotations

import torch


def forward_log_likelihood(
    log_init: torch.Tensor,
    log_trans: torch.Tensor,
    log_emit: torch.Tensor,
    observed: torch.Tensor | None = None,
) -> torch.Tensor:
    """Exact log p(y_{1:T} | x_{1:T}) with the modes summed out.

    log_init: [..., K]; log_trans: [..., T, K, K] (``[t, j, k]`` = log p(a_t=k | a_{t-1}=j),
    entry t=0 unused); log_emit: [..., T, K]; observed: bool [..., T] or None (all).
    Returns [...].
    """
    if observed is not None:
        log_emit = log_emit * observed[..., None].to(log_emit.dtype)
    alpha = log_init + log_emit[..., 0, :]
    for t in range(1, log_emit.shape[-2]):
        alpha = torch.logsumexp(alpha[..., :, None] + log_trans[..., t, :, :], dim=-2)
        alpha = alpha + log_emit[..., t, :]
    return torch.logsumexp(alpha, dim=-1)
