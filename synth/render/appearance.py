"""Random appearance for synthetic RGB crops: skin, clothing patterns, lights, backgrounds.

Pure numpy/cv2 (no GL). Every function draws only from the ``numpy.random.Generator``
it is given, so a sample's image is a function of its seed. Albedo is linear RGB;
lighting is computed per vertex (``shade_vertices``) and handed to the renderer as
sRGB vertex colours, which it interpolates without lighting of its own (pyrender's PBR
shader costs ~5x more on llvmpipe than the whole rest of an RGB sample).
"""
import os
from typing import Any, Dict, List, Optional, Union

import numpy as np

# Monk Skin Tone scale (sRGB), light to dark.
SKIN_TONES_SRGB = np.array([
    [246, 237, 228], [243, 231, 219], [247, 234, 208], [234, 218, 186], [215, 189, 150],
    [160, 126, 86], [130, 92, 67], [96, 65, 52], [58, 49, 42], [41, 36, 32],
], dtype=np.float64) / 255.0

# SMPL joint ids -> body regions (SMPL-H/SMPL-X ids >= 22 are hands, jaw, eyes: skin).
_SHIRT = (3, 6, 9, 13, 14, 16, 17)
_SLEEVES = (18, 19)            # forearms: long sleeves or bare
_PANTS = (0, 1, 2)
_SHINS = (4, 5)                # long trousers or shorts
_SHOES = (7, 8, 10, 11)
_SKIN = (12, 15, 20, 21)

BACKGROUND_KINDS = ("solid", "gradient", "noise")
IMAGE_BACKGROUND_PROBABILITY = 0.75   # with a background folder, the rest are synthetic
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")


def srgb_to_linear(c: Union[float, np.ndarray]) -> np.ndarray:
    """sRGB values (...) in [0, 1] -> linear RGB (...) float64."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: Union[float, np.ndarray]) -> np.ndarray:
    """Linear RGB values (...) -> sRGB (...) float64, clipped to [0, 1]."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def _random_cloth_colour(rng):
    hsv = np.array([rng.uniform(0, 180), rng.uniform(0, 255), rng.uniform(30, 240)], np.uint8)
    import cv2
    rgb = cv2.cvtColor(hsv[None, None], cv2.COLOR_HSV2RGB)[0, 0] / 255.0
    return srgb_to_linear(rgb)


def _pattern(rng, points, base):
    """Per-vertex colours of one garment: solid, stripes or blotches over ``base``."""
    kind = rng.choice(["solid", "solid", "stripes", "blotches"])
    n = len(points)
    if kind == "solid" or n == 0:
        return np.broadcast_to(base, (n, 3)).copy()
    other = _random_cloth_colour(rng)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    if kind == "stripes":
        freq = rng.uniform(40.0, 160.0)  # radians per metre: stripes 2-8 cm wide
        t = (np.sin(freq * points @ d + rng.uniform(0, 2 * np.pi)) > rng.uniform(-0.5, 0.5))
    else:
        field = np.zeros(n)
        for _ in range(3):
            k = rng.normal(size=3) * rng.uniform(10.0, 40.0)
            field += np.sin(points @ k + rng.uniform(0, 2 * np.pi))
        t = field > rng.uniform(0.3, 1.2)
    return np.where(t[:, None], other, base)


def sample_vertex_colors(rng: np.random.Generator, vertices: np.ndarray,
                         labels: Optional[np.ndarray] = None) -> np.ndarray:
    """(V, 3) linear RGB: skin tone, clothing and patterns for one posed body.

    ``vertices`` (V, 3) camera frame, root-relative; ``labels`` (V,) SMPL joint ids or None.
    """
    v = np.asarray(vertices, dtype=np.float64)
    skin = srgb_to_linear(SKIN_TONES_SRGB[rng.integers(len(SKIN_TONES_SRGB))]
                          * rng.uniform(0.92, 1.08, 3))
    colors = np.broadcast_to(skin, v.shape).copy()
    # Mild low-frequency shading variation of the skin.
    colors *= 1.0 + 0.05 * np.sin(v @ rng.normal(size=3) * 8.0)[:, None]
    if rng.uniform() < 0.1:       # sometimes no clothing at all
        return np.clip(colors, 0, 1)
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != (len(v),):
            raise ValueError(f"vertex_labels must be ({len(v)},), got {labels.shape}")
        top = np.isin(labels, _SHIRT + (_SLEEVES if rng.uniform() < 0.5 else ()))
        bottom = np.isin(labels, _PANTS + (_SHINS if rng.uniform() < 0.7 else ()))
        shoes = np.isin(labels, _SHOES)
    else:  # no part labels: split by height in the crop (y is down; the pelvis is at 0)
        y = v[:, 1]
        lo, hi = y.min(), y.max()
        height = max(hi - lo, 1e-6)
        top = (y < rng.uniform(-0.05, 0.05)) & (y > lo + rng.uniform(0.12, 0.18) * height)
        shoes = y > hi - 0.05 * height
        bottom = ~top & ~shoes & (y >= rng.uniform(-0.05, 0.05))
    for region in (top, bottom):
        if region.any():
            colors[region] = _pattern(rng, v[region], _random_cloth_colour(rng))
    if shoes.any():
        colors[shoes] = srgb_to_linear(rng.uniform(0.02, 0.5) * np.ones(3))
    return np.clip(colors, 0, 1)


def sample_lighting(rng: np.random.Generator) -> Dict[str, Any]:
    """A key and a fill directional light (unit directions in the camera frame, travelling
    into the scene), an ambient level and a specular highlight.

    Returns {"lights": [{"direction": (3,), "color": (3,), "intensity": float}, ...],
    "ambient": (3,), "specular": float, "shininess": float}, the form ``shade_vertices`` takes.
    """
    key = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.2, 0.9), 1.0])
    fill = np.array([-np.sign(key[0]) * rng.uniform(0.2, 1.0), rng.uniform(-0.5, 0.5), 1.0])
    return {
        "lights": [
            dict(direction=key / np.linalg.norm(key), color=rng.uniform(0.85, 1.0, 3),
                 intensity=rng.uniform(0.6, 1.1)),
            dict(direction=fill / np.linalg.norm(fill), color=np.ones(3),
                 intensity=rng.uniform(0.05, 0.4)),
        ],
        "ambient": np.full(3, rng.uniform(0.1, 0.35)),
        "specular": rng.uniform(0.0, 0.25),
        "shininess": rng.uniform(8.0, 40.0),
    }


# Neutral studio lighting for inspection renders.
STUDIO_LIGHTING = {
    "lights": [dict(direction=np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0]),
                    color=np.ones(3), intensity=0.8),
               dict(direction=np.array([-0.6, -0.2, 1.0]) / np.linalg.norm([-0.6, -0.2, 1.0]),
                    color=np.ones(3), intensity=0.25)],
    "ambient": np.full(3, 0.25),
    "specular": 0.1,
    "shininess": 20.0,
}


def shade_vertices(albedo: np.ndarray, normals: np.ndarray, lighting: Dict[str, Any]) -> np.ndarray:
    """Per-vertex (Gouraud) Lambert + Blinn-Phong shading in the camera frame.

    albedo (V, 3) linear RGB, normals (V, 3) unit; the camera looks along +z. Normals are
    turned towards the camera, so open or inconsistently wound meshes shade sensibly.
    Returns (V, 3) sRGB in [0, 1] (the renderer interpolates and resolves in sRGB).
    """
    n = np.asarray(normals, dtype=np.float64)
    n = np.where(n[:, 2:3] > 0, -n, n)
    light = np.broadcast_to(np.asarray(lighting["ambient"], np.float64), n.shape).copy()
    spec = np.zeros(len(n))
    to_camera = np.array([0.0, 0.0, -1.0])
    for lamp in lighting["lights"]:
        to_light = -np.asarray(lamp["direction"], np.float64)
        lambert = np.clip(n @ to_light, 0.0, None)
        light += lambert[:, None] * (lamp["intensity"] * np.asarray(lamp["color"], np.float64))
        half = to_light + to_camera
        half /= np.linalg.norm(half)
        spec += lamp["intensity"] * np.clip(n @ half, 0.0, None) ** lighting["shininess"] * (lambert > 0)
    linear = np.asarray(albedo, np.float64) * light + lighting["specular"] * spec[:, None]
    return linear_to_srgb(linear)


_image_lists: Dict[str, List[str]] = {}


def background_images(background_dir: Union[str, os.PathLike]) -> List[str]:
    """Sorted image paths in ``background_dir`` (recursively; cached per process)."""
    key = os.path.abspath(background_dir)
    if key not in _image_lists:
        if not os.path.isdir(key):
            raise ValueError(f"background folder {background_dir!r} does not exist")
        found = []
        for root, dirs, files in os.walk(key):
            dirs.sort()
            found += [os.path.join(root, f) for f in sorted(files)
                      if f.lower().endswith(IMAGE_SUFFIXES)]
        if not found:
            raise ValueError(f"background folder {background_dir!r} holds no images "
                             f"({', '.join(IMAGE_SUFFIXES)})")
        _image_lists[key] = found
    return _image_lists[key]


def _image_background(rng, h, w, background_dir):
    import cv2
    paths = background_images(background_dir)
    path = paths[rng.integers(len(paths))]
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"cannot read background image {path!r}")
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    ih, iw = img.shape[:2]
    scale = rng.uniform(0.4, 1.0)  # crop side as a fraction of the largest that fits
    ch = max(1, int(round(min(ih, iw * h / w) * scale)))
    cw = max(1, int(round(ch * w / h)))
    y0, x0 = rng.integers(0, ih - ch + 1), rng.integers(0, iw - cw + 1)
    crop = img[y0:y0 + ch, x0:x0 + cw]
    if rng.uniform() < 0.5:
        crop = crop[:, ::-1]
    return cv2.resize(crop, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0


def sample_background(rng: np.random.Generator, h: int, w: int,
                      background_dir: Optional[Union[str, os.PathLike]] = None) -> np.ndarray:
    """(H, W, 3) float32 sRGB in [0, 1]: solid, gradient, noise, or a folder image."""
    if background_dir is not None and rng.uniform() < IMAGE_BACKGROUND_PROBABILITY:
        return _image_background(rng, h, w, background_dir)
    kind = BACKGROUND_KINDS[rng.integers(len(BACKGROUND_KINDS))]
    if kind == "solid":
        return np.broadcast_to(rng.uniform(0, 1, 3).astype(np.float32), (h, w, 3)).copy()
    if kind == "gradient":
        a, b = rng.uniform(0, 1, 3), rng.uniform(0, 1, 3)
        ang = rng.uniform(0, 2 * np.pi)
        yy, xx = np.mgrid[0:h, 0:w]
        t = (np.cos(ang) * (xx - w / 2) + np.sin(ang) * (yy - h / 2)) / max(h, w) + 0.5
        t = np.clip(t, 0, 1)[..., None]
        return ((1 - t) * a + t * b).astype(np.float32)
    import cv2
    img = np.zeros((h, w, 3), np.float32)
    for cells in (4, 16, 64):  # coarse-to-fine value noise
        g = rng.uniform(0, 1, (min(cells, h), min(cells, w), 3)).astype(np.float32)
        img += cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC) * rng.uniform(0.1, 0.6)
    img -= img.min()
    return img / max(float(img.max()), 1e-6)


def composite(fg: np.ndarray, bg: np.ndarray, rng: Optional[np.random.Generator] = None,
              blur: bool = False) -> np.ndarray:
    """Premultiplied sRGB RGBA (H, W, 4) uint8 (the render) over an sRGB background
    (H, W, 3) in [0, 1] -> (H, W, 3) uint8. With ``rng``: a little sensor noise, and with
    ``blur`` first a slight Gaussian lens blur (sigma 0.35-0.8 px; it also antialiases
    the edges of a render sampled at pixel centres)."""
    fg = np.asarray(fg, dtype=np.float32) / 255.0
    out = fg[..., :3] + (1.0 - fg[..., 3:]) * np.asarray(bg, dtype=np.float32)
    if rng is not None:
        if blur:
            import cv2
            sigma = rng.uniform(0.35, 0.8)
            out = cv2.GaussianBlur(out, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)
        sigma = rng.uniform(0.0, 0.02)
        out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(sigma)
    return np.clip(255.0 * out + 0.5, 0, 255).astype(np.uint8)
