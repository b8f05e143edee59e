"""Render posed meshes through the weak-perspective crop camera (silhouettes, depth, RGB).

Inputs everywhere: ``vertices`` (N, V, 3) root-relative camera-frame metres (OpenCV
axes: x right, y down, z forward), ``faces`` (F, 3), ``camera`` (N, 3) = (s, tx, ty)
with ``u = s * (X + tx)``, ``v = s * (Y + ty)`` in crop pixels, ``size`` the crop as an
int (square) or (H, W). The projection is orthographic along z, so a silhouette pixel
(r, c) is on exactly when the mesh covers the point (c + 0.5, r + 0.5) of the crop:
masks, depth maps and projected keypoints line up pixel for pixel.

GL is created lazily, once per process (``synth.render.gl_context``); importing this module
creates nothing, so it is safe to import before forking workers.
"""
import os
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from . import appearance
from .gl_context import RenderError, get_renderer, import_pyrender

__all__ = ["render_silhouettes", "render_depth", "render_rgb", "render_shaded", "crop_to_gl", "RenderError"]

_Z_MARGIN = 1.0  # metres between the near plane / the nearest vertex and the far plane

Size = Union[int, Sequence[int]]  # a square crop's side, or (H, W)


def crop_size(size: Size) -> Tuple[int, int]:
    """(H, W) from an int (square crop) or an (H, W) pair."""
    if np.isscalar(size):
        h = w = int(size)
    else:
        h, w = (int(x) for x in size)
    if h <= 0 or w <= 0:
        raise ValueError(f"crop size must be positive, got {size!r}")
    return h, w


def crop_to_gl(vertices: np.ndarray, camera: np.ndarray,
               size: Size) -> Tuple[np.ndarray, float, float, float, float, float]:
    """Map one sample to GL eye coordinates of an orthographic camera at the origin.

    vertices (V, 3) camera frame, camera (3,) = (s, tx, ty). Returns (eye (V, 3) float32,
    xmag, ymag, znear, zfar, z_offset): with ``OrthographicCamera(xmag, ymag, znear, zfar)``
    at the identity pose, GL window x = u and window y = H - v, so the pixel rows read
    back top-down sample v = r + 0.5 and columns u = c + 0.5. The eye frame is the camera
    frame turned by pi about x and scaled by s (pixels; xmag = W/2, ymag = H/2), so
    normals and lighting stay correct: eye z = -s (Z + z_offset), znear/zfar in pixels.
    """
    h, w = crop_size(size)
    s, tx, ty = (float(x) for x in camera)
    v = np.asarray(vertices, dtype=np.float64)
    eye = np.empty(v.shape, dtype=np.float32)
    eye[:, 0] = s * (v[:, 0] + tx) - 0.5 * w
    eye[:, 1] = 0.5 * h - s * (v[:, 1] + ty)
    zmin, zmax = float(v[:, 2].min()), float(v[:, 2].max())
    z_offset = _Z_MARGIN - zmin  # nearest vertex at distance _Z_MARGIN
    eye[:, 2] = -s * (v[:, 2] + z_offset)
    znear, zfar = 0.5 * s * _Z_MARGIN, s * (zmax + z_offset + _Z_MARGIN)
    return eye, 0.5 * w, 0.5 * h, znear, zfar, z_offset


def _check_inputs(vertices, faces, camera):
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    camera = np.asarray(camera, dtype=np.float64)
    if vertices.ndim != 3 or vertices.shape[-1] != 3:
        raise ValueError(f"vertices must be (N, V, 3), got shape {vertices.shape}")
    if faces.ndim != 2 or faces.shape[-1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"faces must be integer (F, 3), got {faces.dtype} {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= vertices.shape[1]):
        raise ValueError(f"faces index vertices outside [0, {vertices.shape[1]})")
    if camera.shape != (vertices.shape[0], 3):
        raise ValueError(f"camera must be (N, 3) = (s, tx, ty) for N={vertices.shape[0]}, "
                         f"got shape {camera.shape}")
    if not np.all(camera[:, 0] > 0):
        raise ValueError("camera scale s must be positive")
    if not (np.isfinite(camera).all() and np.isfinite(vertices).all()):
        raise ValueError("vertices and camera must be finite")
    return vertices, faces.astype(np.uint32), camera


def _render_depth_buffer(eye_faces_cam, h, w):
    """Depth-only pass with one sample per pixel; returns (pyrender depth, znear, zfar)."""
    pyrender = import_pyrender()
    eye, faces, (xmag, ymag, znear, zfar) = eye_faces_cam
    renderer = get_renderer(w, h, samples=0)
    scene = pyrender.Scene(bg_color=(0, 0, 0, 0))
    scene.add(pyrender.Mesh([pyrender.Primitive(positions=eye, indices=faces, mode=4)]))
    scene.add(pyrender.OrthographicCamera(xmag=xmag, ymag=ymag, znear=znear, zfar=zfar))
    return renderer.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY)


_CLOSED = {}


def _is_closed_and_consistent(faces):
    """Every directed edge appears once and its reverse once: a closed, consistently wound
    surface (cached per faces array content)."""
    import hashlib
    key = hashlib.blake2b(np.ascontiguousarray(faces).tobytes(), digest_size=16).digest()
    if key not in _CLOSED:
        e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).astype(np.int64)
        n = int(faces.max()) + 1 if faces.size else 1
        fwd, rev = e[:, 0] * n + e[:, 1], e[:, 1] * n + e[:, 0]
        fwd.sort()
        rev.sort()
        _CLOSED[key] = bool(len(fwd) and np.all(fwd[1:] != fwd[:-1]) and np.array_equal(fwd, rev))
    return _CLOSED[key]


def _depth_faces(faces, vertices):
    """Faces for the depth-only pass, which always culls back faces. A closed, consistently
    wound mesh is drawn once, wound outwards (its silhouette is exactly that of its front
    faces; ~35% faster); any other mesh is drawn with both windings."""
    if _is_closed_and_consistent(faces):
        v = np.asarray(vertices, np.float64)
        signed_volume = np.einsum("ij,ij->i", v[faces[:, 0]], np.cross(v[faces[:, 1]], v[faces[:, 2]])).sum()
        return faces if signed_volume > 0 else np.ascontiguousarray(faces[:, ::-1])
    return np.concatenate([faces, faces[:, ::-1]], axis=0)


def render_silhouettes(vertices: np.ndarray, faces: np.ndarray, camera: np.ndarray, size: Size) -> np.ndarray:
    """(N, V, 3), (F, 3), (N, 3), size -> (N, H, W) bool: pixel centre covered by the mesh."""
    vertices, faces, camera = _check_inputs(vertices, faces, camera)
    h, w = crop_size(size)
    faces2 = _depth_faces(faces, vertices[0]) if len(vertices) else faces
    out = np.zeros((len(vertices), h, w), dtype=bool)
    for i in range(len(vertices)):
        eye, xmag, ymag, znear, zfar, _ = crop_to_gl(vertices[i], camera[i], (h, w))
        depth = _render_depth_buffer((eye, faces2, (xmag, ymag, znear, zfar)), h, w)
        out[i] = depth > 0
    return out


def render_depth(vertices: np.ndarray, faces: np.ndarray, camera: np.ndarray, size: Size) -> np.ndarray:
    """(N, H, W) float32 camera-frame Z (root-relative metres) of the nearest surface at each
    pixel centre, +inf where the mesh does not cover it.

    pyrender converts orthographic depth with the perspective formula; this inverts that
    conversion (depth = 2nf / (f + n - z_ndc (f - n))) back to the linear ortho depth.
    """
    vertices, faces, camera = _check_inputs(vertices, faces, camera)
    h, w = crop_size(size)
    faces2 = _depth_faces(faces, vertices[0]) if len(vertices) else faces
    out = np.full((len(vertices), h, w), np.inf, dtype=np.float32)
    for i in range(len(vertices)):
        eye, xmag, ymag, n, f, z_offset = crop_to_gl(vertices[i], camera[i], (h, w))
        d = _render_depth_buffer((eye, faces2, (xmag, ymag, n, f)), h, w)
        out[i] = _camera_depth(d, n, f, camera[i, 0], z_offset)
    return out


def _camera_depth(d, n, f, s, z_offset):
    """pyrender's depth image of our orthographic camera -> camera-frame Z (+inf off the mesh)."""
    d = np.asarray(d, np.float64)
    out = np.full(d.shape, np.inf, dtype=np.float32)
    hit = d > 0
    z_ndc = (f + n - 2.0 * n * f / d[hit]) / (f - n)
    distance = n + 0.5 * (z_ndc + 1.0) * (f - n)
    out[hit] = distance / s - z_offset
    return out


_INCIDENCE = {}


def _incidence(faces, num_vertices):
    """Sparse (V, F) vertex-face incidence, cached per faces array content."""
    import hashlib

    import scipy.sparse
    key = (hashlib.blake2b(np.ascontiguousarray(faces).tobytes(), digest_size=16).digest(), num_vertices)
    if key not in _INCIDENCE:
        f = np.asarray(faces, np.int64)
        rows = f.reshape(-1)
        cols = np.repeat(np.arange(len(f)), 3)
        _INCIDENCE[key] = scipy.sparse.csr_matrix((np.ones(len(rows)), (rows, cols)),
                                                  shape=(num_vertices, len(f)))
    return _INCIDENCE[key]


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) float32 of positions (V, 3) for counter-clockwise faces (F, 3)."""
    p = np.asarray(positions, dtype=np.float64)
    fn = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    n = _incidence(faces, len(p)) @ fn
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.maximum(norm, 1e-12)).astype(np.float32)


def _render_colored(eye, faces, colors, cam, h, w, samples):
    """One unlit pass of per-vertex sRGB colours -> (premultiplied RGBA (H, W, 4) uint8,
    pyrender depth). samples=4: antialiased, alpha is the coverage (the depth is then
    one sample's, half a pixel off at edges); samples=0: pixel-centre sampling, exact depth."""
    pyrender = import_pyrender()
    xmag, ymag, znear, zfar = cam
    renderer = get_renderer(w, h, samples=samples)
    rgba = np.empty((len(colors), 4), dtype=np.float32)
    rgba[:, :3], rgba[:, 3] = colors, 1.0
    material = pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0),
                                                  doubleSided=True)
    prim = pyrender.Primitive(positions=eye, color_0=rgba, indices=faces, material=material, mode=4)
    scene = pyrender.Scene(bg_color=(0, 0, 0, 0))
    scene.add(pyrender.Mesh([prim]))
    scene.add(pyrender.OrthographicCamera(xmag=xmag, ymag=ymag, znear=znear, zfar=zfar))
    return renderer.render(scene, flags=pyrender.RenderFlags.RGBA | pyrender.RenderFlags.FLAT)


def _per_sample_rngs(rng, n):
    """``rng``: one Generator shared by the batch, or (N,) integer seeds, one per sample
    (then a sample's image depends on its own seed only, whatever the batching)."""
    if isinstance(rng, np.random.Generator):
        return [rng] * n
    seeds = np.asarray(rng)
    if seeds.shape != (n,) or not np.issubdtype(seeds.dtype, np.integer):
        raise ValueError(f"rng must be a numpy Generator or ({n},) integer seeds, got {rng!r:.80}")
    return [np.random.default_rng(int(s)) for s in seeds.astype(np.uint64)]


def render_rgb(vertices: np.ndarray, faces: np.ndarray, camera: np.ndarray, size: Size,
               rng: Union[np.random.Generator, np.ndarray],
               background_dir: Optional[Union[str, os.PathLike]] = None,
               vertex_labels: Optional[np.ndarray] = None,
               return_depth: bool = False) -> Union[np.ndarray, Tuple[np.ndarray, np.ndarray]]:
    """(N, H, W, 3) uint8 synthetic images of the bodies in their crops (and, with
    ``return_depth``, the (N, H, W) camera-frame depth of the same pass, as ``render_depth``).

    Random per sample (drawn from ``rng``: a ``numpy.random.Generator``, or (N,) integer
    seeds, one per sample): skin tone, clothing colours and simple patterns (solid,
    stripes, blotches), a key and a fill light, ambient and specular levels, a background
    (solid, gradient, noise, or a random crop of an image from ``background_dir`` when
    given), a slight lens blur (which also antialiases the edges) and sensor noise.
    ``vertex_labels`` (V,) SMPL joint ids (e.g. ``model.weights.argmax(1)``) place
    clothing on body parts; without them the body is split by height in the crop.
    The body is drawn with one sample per pixel centre, like the silhouettes, so the
    image, its silhouette and the keypoints line up (4x MSAA costs 2.5x here on llvmpipe).
    """
    vertices, faces, camera = _check_inputs(vertices, faces, camera)
    h, w = crop_size(size)
    rngs = _per_sample_rngs(rng, len(vertices))
    out = np.empty((len(vertices), h, w, 3), dtype=np.uint8)
    depth = np.empty((len(vertices), h, w), dtype=np.float32) if return_depth else None
    for i, r in enumerate(rngs):
        eye, xmag, ymag, znear, zfar, z_offset = crop_to_gl(vertices[i], camera[i], (h, w))
        albedo = appearance.sample_vertex_colors(r, vertices[i], vertex_labels)
        colors = appearance.shade_vertices(albedo, vertex_normals(vertices[i], faces),
                                           appearance.sample_lighting(r))
        fg, d = _render_colored(eye, faces, colors, (xmag, ymag, znear, zfar), h, w, samples=0)
        bg = appearance.sample_background(r, h, w, background_dir)
        out[i] = appearance.composite(fg, bg, r, blur=True)
        if return_depth:
            depth[i] = _camera_depth(d, znear, zfar, camera[i, 0], z_offset)
    return (out, depth) if return_depth else out


def render_shaded(vertices: np.ndarray, faces: np.ndarray, camera: np.ndarray, size: Size,
                  color: Sequence[float] = (0.75, 0.72, 0.68),
                  background: Sequence[float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """(N, H, W, 3) uint8 neutral shaded renders (fixed studio lights from the camera side,
    4x antialiased) for inspection; ``color`` and ``background`` are sRGB in [0, 1]."""
    vertices, faces, camera = _check_inputs(vertices, faces, camera)
    h, w = crop_size(size)
    bg = np.broadcast_to(np.asarray(background, np.float32), (h, w, 3))
    albedo = np.broadcast_to(appearance.srgb_to_linear(color), (vertices.shape[1], 3))
    out = np.empty((len(vertices), h, w, 3), dtype=np.uint8)
    for i in range(len(vertices)):
        eye, xmag, ymag, znear, zfar, _ = crop_to_gl(vertices[i], camera[i], (h, w))
        colors = appearance.shade_vertices(albedo, vertex_normals(vertices[i], faces),
                                           appearance.STUDIO_LIGHTING)
        fg, _ = _render_colored(eye, faces, colors, (xmag, ymag, znear, zfar), h, w, samples=4)
        out[i] = appearance.composite(fg, bg)
    return out
