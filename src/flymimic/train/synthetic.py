"""The built-in task: a driven damped oscillator observed at irregular times.

Needs no data on disk, so every command (``flymimic demo``, ``train``, ``tune``) and the tests
can run anywhere. Inputs are a piecewise-constant 2-d drive (plus, by default, the elapsed time
as a third feature so that discrete-time models see the clock too); timespans are the elapsed
times (0.1..0.5 s); the target is the oscillator's position. A model must learn dynamics.
"""

from __future__ import annotations

import torch

from flymimic.train.data import Episode


def oscillator_batch(
    batch: int, steps: int, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Driven damped oscillator x'' = -w^2 x - 2 z w x' + (u_1 - 0.5 u_2), irregular sampling.

    Returns inputs [B, T, 2] (the drive), timespans [B, T] (0.1..0.5 s) and targets [B, T, 1]
    (the position after each interval, scaled to unit size).
    """
    omega, zeta = 2.0, 0.25
    hold = torch.randint(3, 9, (batch,), generator=generator)
    levels = torch.randn(batch, steps, 2, generator=generator)
    index = (torch.arange(steps).unsqueeze(0) // hold.unsqueeze(1)).clamp(max=steps - 1)
    u = torch.gather(levels, 1, index.unsqueeze(-1).expand(-1, -1, 2))
    dt = 0.1 + 0.4 * torch.rand(batch, steps, generator=generator)
    x = torch.zeros(batch)
    v = torch.zeros(batch)
    positions = []
    substeps = 20
    for t in range(steps):
        force = u[:, t, 0] - 0.5 * u[:, t, 1]
        h = dt[:, t] / substeps
        for _ in range(substeps):  # semi-implicit Euler, accurate at this step size
            v = v + h * (force - omega**2 * x - 2 * zeta * omega * v)
            x = x + h * v
        positions.append(x)
    y = torch.stack(positions, 1).unsqueeze(-1) * 2.0
    return u, dt, y


def oscillator_episodes(
    count: int, min_length: int, max_length: int, seed: int, dt_as_input: bool = True
) -> list[Episode]:
    """``count`` episodes with lengths uniform in [min_length, max_length]."""
    if count < 0 or min_length < 1 or max_length < min_length:
        raise ValueError(
            f"oscillator: need count >= 0 and 1 <= min_length <= max_length, got "
            f"{count}, {min_length}, {max_length}"
        )
    if count == 0:
        return []
    generator = torch.Generator().manual_seed(seed)
    u, dt, y = oscillator_batch(count, max_length, generator)
    lengths = torch.randint(min_length, max_length + 1, (count,), generator=generator).tolist()
    episodes = []
    for i, n in enumerate(lengths):
        inputs = torch.cat([u[i, :n], dt[i, :n, None]], -1) if dt_as_input else u[i, :n]
        episodes.append(
            Episode(
                inputs.numpy(),
                y[i, :n].numpy(),
                dt[i, :n].numpy(),
                meta={"id": f"oscillator-{seed}-{i}"},
            )
        )
    return episodes


def oscillator_task(
    episodes: int = 48,
    min_length: int = 40,
    max_length: int = 160,
    synthetic_episodes: int = 0,
    dt_as_input: bool = True,
    seed: int = 0,
):
    """TaskData with source ``demonstrations`` and, if asked, a train-only-style source
    ``synthetic`` (same process, other seed) to exercise train-only sources."""
    from flymimic.train.tasks import TaskData

    sources = {
        "demonstrations": oscillator_episodes(episodes, min_length, max_length, seed, dt_as_input)
    }
    if synthetic_episodes:
        sources["synthetic"] = oscillator_episodes(
            synthetic_episodes, min_length, max_length, seed + 7919, dt_as_input
        )
    return TaskData(sources=sources, input_size=3 if dt_as_input else 2, target_size=1)
