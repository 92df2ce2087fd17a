"""A small numpy z-buffer rasteriser for contact sheets and error heat-maps: orthographic views of
template meshes, Lambert-shaded, optionally coloured per vertex. No OpenGL, no window, no bpy.
"""

from __future__ import annotations

import numpy as np

VIEWS = {  # view name -> (right, up, towards the viewer) axes in the body frame (Z up, facing -Y)
    "front": (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0])),
    "side": (np.array([0, -1.0, 0]), np.array([0, 0, 1.0]), np.array([-1.0, 0, 0])),
    "back": (np.array([-1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])),
}


def render(
    verts: np.ndarray,
    faces: np.ndarray,
    *,
    view: str = "front",
    size: tuple[int, int] = (160, 240),
    extent: tuple[float, float, float, float] | None = None,
    colors: np.ndarray | None = None,
    background: float = 1.0,
) -> np.ndarray:
    """Render one mesh. verts (V, 3) metres, faces (F, 3). Returns an (H, W, 3) float image in [0,
    1].

    extent (xmin, xmax, ymin, ymax) in view coordinates fixes the framing so that several renders
    share a scale; by default the mesh is fitted. colors (V, 3) in [0, 1] tints the shading.
    """
    right, up, toward = VIEWS[view]
    w, h = size
    x, y, depth = verts @ right, verts @ up, verts @ toward
    if extent is None:
        extent = fit_extent(verts, view, pad=0.05)
    xmin, xmax, ymin, ymax = extent
    scale = min((w - 1) / (xmax - xmin), (h - 1) / (ymax - ymin))
    px = (x - 0.5 * (xmin + xmax)) * scale + 0.5 * (w - 1)
    py = 0.5 * (h - 1) - (y - 0.5 * (ymin + ymax)) * scale

    v0, v1, v2 = (verts[faces[:, k]] for k in range(3))
    fn = np.cross(v1 - v0, v2 - v0)
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
    light = np.array([0.35, 0.45, 0.82])  # from the viewer, up and to the right, in view axes
    ldir = light[0] * right + light[1] * up + light[2] * toward
    shade = 0.25 + 0.75 * np.abs(fn @ ldir)  # two-sided: open rims and inner mouth still shade
    base = np.full((len(faces), 3), 0.82) if colors is None else colors[faces].mean(axis=1)
    fcol = base * shade[:, None]

    zbuf = np.full(h * w, -np.inf)
    img = np.full((h * w, 3), background)
    fx, fy, fz = px[faces], py[faces], depth[faces]
    x0 = np.floor(fx.min(1)).astype(int)
    y0 = np.floor(fy.min(1)).astype(int)
    span = int(np.ceil(max((fx.max(1) - x0).max(), (fy.max(1) - y0).max()))) + 1
    den = (fy[:, 1] - fy[:, 2]) * (fx[:, 0] - fx[:, 2]) + (fx[:, 2] - fx[:, 1]) * (
        fy[:, 0] - fy[:, 2]
    )
    ok = np.abs(den) > 1e-12
    fx, fy, fz, x0, y0, den, fcol = fx[ok], fy[ok], fz[ok], x0[ok], y0[ok], den[ok], fcol[ok]
    for dy in range(span + 1):
        for dx in range(span + 1):
            cx, cy = x0 + dx, y0 + dy
            a = (
                (fy[:, 1] - fy[:, 2]) * (cx - fx[:, 2]) + (fx[:, 2] - fx[:, 1]) * (cy - fy[:, 2])
            ) / den
            b = (
                (fy[:, 2] - fy[:, 0]) * (cx - fx[:, 2]) + (fx[:, 0] - fx[:, 2]) * (cy - fy[:, 2])
            ) / den
            c = 1 - a - b
            inside = (
                (a >= -1e-9)
                & (b >= -1e-9)
                & (c >= -1e-9)
                & (cx >= 0)
                & (cx < w)
                & (cy >= 0)
                & (cy < h)
            )
            if not inside.any():
                continue
            z = (a * fz[:, 0] + b * fz[:, 1] + c * fz[:, 2])[inside]
            pix = (cy * w + cx)[inside]
            col = fcol[inside]
            order = np.argsort(z)  # the nearest write lands last
            pix, z, col = pix[order], z[order], col[order]
            closer = z > zbuf[pix]
            pix, z, col = pix[closer], z[closer], col[closer]
            zbuf[pix] = z
            img[pix] = col
    return img.reshape(h, w, 3)


def fit_extent(
    verts: np.ndarray, view: str = "front", pad: float = 0.05
) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) view-space box around one or many meshes ((..., V, 3))."""
    right, up, _ = VIEWS[view]
    x, y = verts @ right, verts @ up
    return (x.min() - pad, x.max() + pad, y.min() - pad, y.max() + pad)


def error_colors(err_mm: np.ndarray, vmax: float = 30.0) -> np.ndarray:
    """(V,) errors in mm -> (V, 3) colours from white-blue (0) through yellow to red (>= vmax)."""
    t = np.clip(err_mm / vmax, 0, 1)[:, None]
    stops = np.array([[0.75, 0.85, 1.0], [1.0, 0.9, 0.2], [0.9, 0.1, 0.1]])
    lo = np.where(t < 0.5, stops[0], stops[1])
    hi = np.where(t < 0.5, stops[1], stops[2])
    f = np.where(t < 0.5, t * 2, t * 2 - 1)
    return lo + (hi - lo) * f
