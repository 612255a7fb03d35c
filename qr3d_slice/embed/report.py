"""What an embedding did: the paper's Table 1 for the run, and pictures.

* `table1` / `report_dict`: modules, Ob_lim, global offsets, N_lim %,
  N_offmax, N_lim % after the local offsets, time (s), and W per offset point.
* `obscurance_png`: the colour-coded obscurance map of the code region (the
  paper's Fig. 10): every offset point's W, blue (dark enough) to red (open).
* `shaded_png`: the grooved surface seen from +k, shaded by depth and slope.
"""

from __future__ import annotations

import io

import numpy as np

from .pipeline import Embedding

PX_PER_MODULE = 10


def report_dict(emb: Embedding, ob_lim: float, n_offmax: int, name: str, *,
                points: bool = True) -> dict:
    """The run's figures; with points, W and depth of every offset point too."""
    gr = emb.grooves
    rep = {
        "model": name,
        "modules": f"{emb.grid.n}x{emb.grid.n}",
        "module_mm": emb.grid.module_mm,
        "ob_lim": ob_lim,
        "global_offsets": gr.global_offsets,
        "n_lim_percent": round(gr.n_lim_global, 2),
        "n_offmax": n_offmax,
        "local_offsets_done": gr.local_offsets,
        "n_lim_local_percent": None if gr.n_lim_local is None else round(gr.n_lim_local, 2),
        "time_s": round(emb.seconds, 3),
        "d_max_mm": gr.d_max,
        "offset_points": int(len(gr.w)),
        "max_depth_mm": float(gr.depth.max()),
        "min_material_left_mm": None if not np.isfinite(gr.min_thickness) else gr.min_thickness,
        "normal_turn_deg": round(emb.knots.normal_turn_deg, 2),
        "warnings": list(emb.warnings),
    }
    if points:
        rep["points"] = [{"x": round(float(x), 4), "y": round(float(y), 4), "w": round(float(w), 4),
                          "depth_mm": round(float(-z), 4)}
                         for (x, y), w, z in zip(gr.planar, gr.w, gr.points[:, 2])]
    return rep


def _cell(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def table1(rep: dict) -> str:
    """The paper's Table 1 row for this run, as text ("-" where a figure is
    unknown, e.g. the time of an embedding read back from a file)."""
    head = ("model", "# of modules", "Ob_lim", "# of offsets", "N_lim (%)", "N_offmax",
            "N_lim (%) local", "time (s)")
    row = (str(rep.get("model", "")), str(rep.get("modules", "")), _cell(rep.get("ob_lim"), "g"),
           _cell(rep.get("global_offsets"), "d"), _cell(rep.get("n_lim_percent"), ".1f"),
           _cell(rep.get("n_offmax"), "d"), _cell(rep.get("n_lim_local_percent"), ".1f"),
           _cell(rep.get("time_s"), ".2f"))
    widths = [max(len(a), len(b)) for a, b in zip(head, row)]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()
    return "\n".join([line(head), line(row)])


def _colormap(t: np.ndarray) -> np.ndarray:
    """Blue -> cyan -> green -> yellow -> red for t in [0, 1] (uint8 RGB)."""
    stops = np.array([[0, 0, 160], [0, 170, 255], [40, 200, 60], [250, 220, 0], [220, 30, 20]], float)
    x = np.clip(t, 0, 1) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[..., None]
    return (stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)


def _pixel_centres(emb: Embedding, margin_modules: float = 1.0):
    g = emb.grid
    half = 0.5 * g.size_mm + margin_modules * g.module_mm
    n = int(round(2 * half / g.module_mm * PX_PER_MODULE))
    c = -half + (np.arange(n) + 0.5) * (2 * half / n)
    x, y = np.meshgrid(c, -c)  # image rows run down = -y
    return x, y


def obscurance_png(emb: Embedding, ob_lim: float) -> bytes:
    from PIL import Image
    from scipy.spatial import cKDTree

    gr = emb.grooves
    x, y = _pixel_centres(emb)
    img = np.full(x.shape + (3,), 235, np.uint8)
    dark = emb.grid.dark_at(x, y)
    _, idx = cKDTree(gr.planar).query(np.column_stack([x[dark], y[dark]]))
    # W / (2 ob_lim): points at the limit are mid-scale (green), darker blue.
    img[dark] = _colormap(gr.w[idx] / (2 * ob_lim))
    return _png(Image.fromarray(img))


def shaded_png(emb: Embedding) -> bytes:
    """The grooved height field seen from +k: Lambert shading under a light
    near k, darkened with depth so the code shows as it would in a print."""
    from PIL import Image

    fld = emb.grooves.field
    h = np.asarray(fld.heights, float)
    top = np.nanpercentile(h, 99)
    gx, gy = np.gradient(np.nan_to_num(h, nan=top), fld.dx)
    n = np.dstack([-gx, -gy, np.ones_like(h)])
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    light = np.array([-0.3, 0.4, 1.0]) / np.linalg.norm([-0.3, 0.4, 1.0])
    lambert = np.clip(n @ light, 0, 1)
    depth = np.clip((top - h) / (3 * emb.grid.module_mm), 0, 1)
    shade = np.nan_to_num(0.25 + 0.75 * lambert * (1 - 0.85 * depth), nan=0.0)
    # heights[i, j] is at x_i, y_j: image rows are -y, columns x.
    img = (255 * np.clip(shade, 0, 1)).T[::-1].astype(np.uint8)
    scale = max(1, int(round(PX_PER_MODULE * fld.dx / emb.grid.module_mm * 2)))
    im = Image.fromarray(img)
    return _png(im.resize((im.width * scale, im.height * scale), Image.NEAREST))


def _png(im) -> bytes:
    buf = io.BytesIO()
    im.save(buf, format="PNG")
    return buf.getvalue()
