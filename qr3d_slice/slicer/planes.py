"""Where the layers are: (z_bottom, z_top) of every layer of a part.

The first layer is ``process.first_layer_height_mm`` thick, the others
``process.layer_height_mm``.  What is left at the top rarely fits a whole
layer; the rule for the remainder r (0 < r < layer height h):

* r >= h/2: the last layer is r thick (between h/2 and h);
* r <  h/2: the last whole layer and r are shared equally by the last two
  layers, each (h + r)/2 thick (between h/2 and 3h/4);
* when the part is only the first layer and a sliver, the first layer is
  made first + r thick (one layer).

So every layer but the first is between h/2 and h thick, never thicker
than planned, and the top plane is exactly the part's height.  The slicer
cuts each layer at its mid-height (``mid_heights``); ``layer.make_layers``
pairs the planes with the regions it returns.
"""

from __future__ import annotations

from ..errors import QR3DError

_EPS = 1e-9


def layer_planes(profile, height: float) -> list[tuple[float, float]]:
    """(z_bottom, z_top) for each layer of a part ``height`` mm tall, from 0."""
    h = float(profile.process.layer_height_mm)
    first = float(profile.process.first_layer_height_mm)
    height = float(height)
    if not height > 0:
        raise QR3DError(None, "$", f"the part's height must be > 0 to slice it, not {height:g} mm")
    if height > float(profile.printer.height_mm):
        raise QR3DError(None, "printer.height_mm",
                        f"the part is {height:g} mm tall; the build volume is "
                        f"{profile.printer.height_mm:g} mm")
    if height <= first + 0.5 * h + _EPS:
        # a single layer: the whole part (a sliver more than the first layer at most)
        return [(0.0, height)]

    thick = [first]
    n_full = int((height - first + _EPS) // h)
    thick += [h] * n_full
    r = height - first - n_full * h
    if r > _EPS:
        if r >= 0.5 * h - _EPS:
            thick.append(r)
        elif n_full >= 1:
            thick[-1:] = [(h + r) / 2.0] * 2
        else:  # pragma: no cover - handled by the single-layer case above
            thick[0] += r

    planes: list[tuple[float, float]] = []
    z = 0.0
    for t in thick:
        planes.append((z, z + t))
        z += t
    # the top is the part's height exactly, not an accumulated sum
    planes[-1] = (planes[-1][0], height)
    return planes


def mid_heights(planes: list[tuple[float, float]]) -> list[float]:
    """Where the slicer cuts: the middle of each layer."""
    return [(a + b) / 2.0 for a, b in planes]
