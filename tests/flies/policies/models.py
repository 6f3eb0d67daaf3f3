"""Tiny untrained models of every kind an actor wraps (seeded: the same weights every call)."""

import torch

from flymimic.nn import build, build_policy


def tiny(kind, **hparams):
    """``hparams``: more VRNN fields (e.g. proposal="paper")."""
    torch.manual_seed(0)
    if kind == "vrnn":
        return build_policy(
            "vrnn", 151, 9, hidden_size=8, head_units=8, gaussian_size=2, discrete_size=3,
            **hparams,
        )  # fmt: skip
    if kind == "srnn":
        return build_policy("srnn", 151, 9, units=8, bins=7)
    return build("gru", 151, 18, units=8)
