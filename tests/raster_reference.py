"""An independent CPU rasteriser (numpy) to check the GL renderer against.

Samples pixel centres, the convention of docs/conventions.md: pixel (r, c) is covered
when the point (c + 0.5, r + 0.5) lies inside (or on the edge of) a triangle; the
depth at a covered centre is the smallest barycentric-interpolated z. Triangles are
drawn one at a time (no even-odd filling of overlaps, unlike one cv2.fillPoly call).
"""
import numpy as np


def project(vertices, camera):
    """Weak-perspective crop projection: u = s (X + tx), v = s (Y + ty)."""
    s, tx, ty = camera
    v = np.asarray(vertices, np.float64)
    return np.stack([s * (v[:, 0] + tx), s * (v[:, 1] + ty)], axis=1)


def rasterize(uv, z, faces, size):
    """uv (V, 2) crop pixels, z (V,), faces (F, 3) -> (mask (H, W) bool, depth (H, W), +inf off),
    plus ``edge`` (H, W) bool: centres within 1e-6 px of some triangle's edge (ties)."""
    h, w = size
    uv = np.asarray(uv, np.float64)
    z = np.asarray(z, np.float64)
    depth = np.full((h, w), np.inf)
    edge = np.zeros((h, w), bool)
    for tri in np.asarray(faces):
        p = uv[tri]
        c0, c1 = int(np.floor(p[:, 0].min() - 0.5)), int(np.ceil(p[:, 0].max() - 0.5))
        r0, r1 = int(np.floor(p[:, 1].min() - 0.5)), int(np.ceil(p[:, 1].max() - 0.5))
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, w - 1), min(r1, h - 1)
        if c0 > c1 or r0 > r1:
            continue
        xs = np.arange(c0, c1 + 1) + 0.5
        ys = np.arange(r0, r1 + 1) + 0.5
        X, Y = np.meshgrid(xs, ys)
        (x0, y0), (x1, y1), (x2, y2) = p
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-12:
            continue
        # Edge functions (barycentric numerators), sign-normalised by the area.
        e0 = ((x2 - x1) * (Y - y1) - (y2 - y1) * (X - x1)) / area
        e1 = ((x0 - x2) * (Y - y2) - (y0 - y2) * (X - x2)) / area
        e2 = 1.0 - e0 - e1
        tol = -1e-9  # ties (centres on an edge) count as inside; see ``edge``
        inside = (e0 >= tol) & (e1 >= tol) & (e2 >= tol)
        lens = [np.hypot(x2 - x1, y2 - y1), np.hypot(x0 - x2, y0 - y2), np.hypot(x1 - x0, y1 - y0)]
        dist = np.minimum.reduce([np.abs(e) * abs(area) / max(L, 1e-12) for e, L in zip((e0, e1, e2), lens)])
        edge[r0:r1 + 1, c0:c1 + 1] |= inside & (dist < 1e-6)
        zi = e0 * z[tri[0]] + e1 * z[tri[1]] + e2 * z[tri[2]]
        block = depth[r0:r1 + 1, c0:c1 + 1]
        np.minimum(block, np.where(inside, zi, np.inf), out=block)
    return np.isfinite(depth), depth, edge
