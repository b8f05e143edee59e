"""Synthetic RGB crops: deterministic per seed, the body where its silhouette is, the
background (including user images) elsewhere."""
import cv2
import mesh_bodies as mb
import numpy as np
import pytest
from render_worker import gl_call
from scipy import ndimage

from synth.render import appearance
from synth.render import crops as render

SIZE = (72, 56)


def _batch(n=4, seed=5):
    rng = np.random.default_rng(seed)
    bodies = [mb.posed_body(rng, radius=0.06) for _ in range(n)]
    v = np.stack([b[0] for b in bodies])
    cam = np.stack([mb.fit_camera(b[0], SIZE) for b in bodies])
    return v, bodies[0][1], cam


def _rgb_with_image_backgrounds(v, f, cam, seeds, folder):
    saved = appearance.IMAGE_BACKGROUND_PROBABILITY
    appearance.IMAGE_BACKGROUND_PROBABILITY = 1.0
    try:
        rgb = render.render_rgb(v, f, cam, SIZE, seeds, background_dir=folder)
    finally:
        appearance.IMAGE_BACKGROUND_PROBABILITY = saved
    return rgb, render.render_silhouettes(v, f, cam, SIZE)


def _rgb_cases(v, f, cam):
    seeds = np.array([11, 12, 13, 14])
    a = render.render_rgb(v, f, cam, SIZE, seeds)
    b = np.concatenate([render.render_rgb(v[i:i + 1], f, cam[i:i + 1], SIZE, seeds[i:i + 1])
                        for i in range(len(v))])
    c = render.render_rgb(v, f, cam, SIZE, seeds + 100)
    g1 = render.render_rgb(v, f, cam, SIZE, np.random.default_rng(7))
    g2 = render.render_rgb(v, f, cam, SIZE, np.random.default_rng(7))
    return a, b, c, g1, g2


def _shaded_and_masks(v, f, cam):
    return render.render_shaded(v, f, cam, SIZE), render.render_silhouettes(v, f, cam, SIZE)


def _rgb_depth_and_depth(v, f, cam):
    rgb, d = render.render_rgb(v, f, cam, SIZE, np.arange(len(v)), return_depth=True)
    return rgb, d, render.render_depth(v, f, cam, SIZE), render.render_rgb(v, f, cam, SIZE, np.arange(len(v)))


def test_rgb_pass_depth_matches_the_depth_pass():
    v, f, cam = _batch(n=2)
    rgb, d_rgb, d, rgb2 = gl_call(_rgb_depth_and_depth, v, f, cam)
    assert np.array_equal(rgb, rgb2)
    assert np.array_equal(np.isinf(d_rgb), np.isinf(d))
    np.testing.assert_allclose(d_rgb[np.isfinite(d)], d[np.isfinite(d)], atol=1e-3)


def test_rgb_is_deterministic_per_sample_seed():
    v, f, cam = _batch()
    a, b, c, g1, g2 = gl_call(_rgb_cases, v, f, cam)
    assert a.shape == (4,) + SIZE + (3,) and a.dtype == np.uint8
    assert np.array_equal(a, b)          # per-sample seeds: batching does not matter
    assert np.array_equal(g1, g2)        # same Generator state, same images
    assert all(not np.array_equal(a[i], c[i]) for i in range(4))
    assert all(a[i].std() > 5 for i in range(4))


def test_body_over_image_background_where_the_silhouette_is(tmp_path):
    colour = (20, 200, 90)
    img = np.zeros((40, 30, 3), np.uint8)
    img[:] = colour
    cv2.imwrite(str(tmp_path / "green.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    (tmp_path / "notes.txt").write_text("not an image")
    v, f, cam = _batch()
    rgb, masks = gl_call(_rgb_with_image_backgrounds, v, f, cam, np.arange(4), str(tmp_path))
    body_differs = []
    for i in range(4):
        diff = np.abs(rgb[i].astype(int) - colour).max(axis=-1)
        outside = ~ndimage.binary_dilation(masks[i])
        inside = ndimage.binary_erosion(masks[i])
        assert diff[outside].mean() < 8 and np.percentile(diff[outside], 99.9) < 30
        # foreground (clearly not background) only where the silhouette is (1 px border)
        assert not ((diff > 40) & outside).any()
        body_differs.append(np.mean(diff[inside] > 30))
    assert np.median(body_differs) > 0.5


def test_background_folder_errors(tmp_path):
    with pytest.raises(ValueError, match="no images"):
        appearance.background_images(str(tmp_path))
    with pytest.raises(ValueError, match="does not exist"):
        appearance.background_images(str(tmp_path / "missing"))


def test_synthetic_backgrounds_and_appearance_are_valid(rng):
    for _ in range(12):
        bg = appearance.sample_background(rng, 20, 30)
        assert bg.shape == (20, 30, 3) and bg.dtype == np.float32
        assert bg.min() >= 0 and bg.max() <= 1
    v, f, _ = _batch(n=1)
    labels = rng.integers(0, 24, v.shape[1])
    for lab in (None, labels):
        col = appearance.sample_vertex_colors(rng, v[0], lab)
        assert col.shape == v[0].shape and col.min() >= 0 and col.max() <= 1
    with pytest.raises(ValueError, match="vertex_labels"):
        appearance.sample_vertex_colors(rng, v[0], labels[:-1])
    shaded = appearance.shade_vertices(np.full((3, 3), 0.5), np.eye(3), appearance.sample_lighting(rng))
    assert shaded.shape == (3, 3) and shaded.min() >= 0 and shaded.max() <= 1


def test_shaded_render_is_white_outside_and_shaded_inside():
    v, f, cam = _batch(n=2)
    shaded, masks = gl_call(_shaded_and_masks, v, f, cam)
    for i in range(2):
        outside = ~ndimage.binary_dilation(masks[i])
        inside = ndimage.binary_erosion(masks[i])
        assert (shaded[i][outside] == 255).all()
        assert (shaded[i][inside] < 250).all(axis=-1).mean() > 0.95
        assert shaded[i][inside].std() > 3  # lighting varies over the body
