"""Objects in a scene that look like the target: the patio's hardest distractors.

The thesis's Urban Patio puts "other chairs of different types, colours (including red) and
sizes" around the target. Ours draws each distractor chair's style, colour and size at
random, so now and then one is a red camping chair, the target's twin but for its size.
From one camera, size trades against distance, so no policy can tell such a twin from the
target by its look alone. Counting the twins in view at the start lets the report split a
scene's success rate into flights a policy could be expected to win and flights where it
had to guess.

An object looks like the target when it is built from the same primitives (kinds in the
same order), every primitive's colour is within ``colour_tol`` per linear-RGB channel, and
its sizes are the target's scaled by one factor, to within ``shape_tol``: same type and
colour, any size.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flymimic.drone.world.geometry import Primitive
from flymimic.drone.world.scene import SceneInstance


def looks_like(
    obj: Sequence[Primitive],
    target: Sequence[Primitive],
    colour_tol: float = 0.15,
    shape_tol: float = 0.1,
) -> bool:
    """Same primitive kinds, colours within ``colour_tol``, sizes one common factor apart."""
    if len(obj) != len(target) or any(a.kind != b.kind for a, b in zip(obj, target, strict=True)):
        return False
    if any(
        np.max(np.abs(np.subtract(a.colour, b.colour))) > colour_tol
        for a, b in zip(obj, target, strict=True)
    ):
        return False
    ratio = np.array([a.size for a in obj], float) / np.array([b.size for b in target], float)
    return bool(ratio.max() <= ratio.min() * (1.0 + shape_tol))


def lookalike_centres(scene: SceneInstance, target: str) -> np.ndarray:
    """[N, 3] centres of the objects (not the target itself) that look like ``target``.

    A centre is the object's ground position at the target's centre height, the point the
    judge projects for the target itself.
    """
    spans = scene.spans
    if len(spans) != len(scene.footprints):
        raise ValueError("scene has no primitive spans; build it with scene.instantiate")
    index = next(i for i, f in enumerate(scene.footprints) if f[0] == target)
    a, b = spans[index]
    own = scene.primitives[a:b]
    height = float(scene.targets[target][2])
    out = [
        (x, y, height)
        for i, ((_, x, y, _), (lo, hi)) in enumerate(zip(scene.footprints, spans, strict=True))
        if i != index and looks_like(scene.primitives[lo:hi], own)
    ]
    return np.array(out, float).reshape(-1, 3)
