"""Bit-packed masks and the crop -> GL camera mapping (no GL context needed)."""
import numpy as np
import pytest
from raster_reference import project, rasterize

from synth.render.crops import crop_to_gl
from synth.shards.masks import pack_masks, packed_width, unpack_masks


@pytest.mark.parametrize("width", [1, 7, 8, 13, 224])
def test_packed_masks_round_trip(rng, width):
    masks = rng.uniform(size=(5, 9, width)) < 0.3
    packed = pack_masks(masks)
    assert packed.dtype == np.uint8 and packed.shape == (5, 9, packed_width(width))
    assert packed.shape[-1] == -(-width // 8)
    back = unpack_masks(packed, width)
    assert back.dtype == bool and np.array_equal(back, masks)
    assert np.array_equal(unpack_masks(packed[2], width), masks[2])  # one sample


def test_packed_layout_is_packbits_along_width():
    m = np.zeros((1, 2, 10), bool)
    m[0, 0, 0] = m[0, 1, 9] = True
    p = pack_masks(m)
    assert p[0, 0, 0] == 0b10000000 and p[0, 1, 1] == 0b01000000
    assert np.array_equal(p, np.packbits(m, axis=-1))


def test_unpack_rejects_wrong_width_or_dtype():
    p = pack_masks(np.ones((2, 4, 13), bool))
    with pytest.raises(ValueError, match="bytes per row"):
        unpack_masks(p, 24)
    with pytest.raises(ValueError, match="uint8"):
        unpack_masks(p.astype(np.int16), 13)


@pytest.mark.parametrize("size", [(48, 64), (64, 48), 56])
def test_crop_to_gl_puts_window_coordinates_on_crop_pixels(rng, size):
    """GL window x must equal u and (H - window y) must equal v, for any (s, tx, ty)."""
    from synth.render.gl_context import import_pyrender
    pyrender = import_pyrender()  # imports only: no context is created
    h, w = (size, size) if np.isscalar(size) else size
    pts = rng.normal(0, 0.5, (50, 3))
    cam = np.array([rng.uniform(20, 60), rng.uniform(-1, 1), rng.uniform(-1, 1)])
    eye, xmag, ymag, znear, zfar, z_offset = crop_to_gl(pts, cam, size)
    P = pyrender.OrthographicCamera(xmag=xmag, ymag=ymag, znear=znear, zfar=zfar).get_projection_matrix(w, h)
    clip = np.c_[eye, np.ones(len(eye))] @ P.T
    ndc = clip[:, :3] / clip[:, 3:]
    win_x, win_y = (ndc[:, 0] + 1) / 2 * w, (ndc[:, 1] + 1) / 2 * h
    uv = project(pts, cam)
    np.testing.assert_allclose(win_x, uv[:, 0], atol=1e-3)
    np.testing.assert_allclose(h - win_y, uv[:, 1], atol=1e-3)
    assert np.all((ndc[:, 2] > -1) & (ndc[:, 2] < 1))  # every point between the clip planes
    # The eye frame is the camera frame turned by pi about x, scaled by s (lighting stays right).
    d = eye - eye[:1]
    np.testing.assert_allclose(d, cam[0] * (pts - pts[:1]) * [1, -1, -1], rtol=1e-4, atol=1e-3)


def test_reference_rasteriser_samples_pixel_centres():
    # Square [1.4, 4.6] x [2.5, 3.6]: centres 1.5..4.5 in x (cols 1-4), 2.5 (tie, on) .. 3.5 in y.
    uv = np.array([[1.4, 2.5], [4.6, 2.5], [4.6, 3.6], [1.4, 3.6]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    mask, depth, edge = rasterize(uv, np.zeros(4), faces, (6, 7))
    expected = np.zeros((6, 7), bool)
    expected[2:4, 1:5] = True
    assert np.array_equal(mask, expected)
    assert edge[2, 1:5].all() and not edge[3].any()


def test_keypoint_visibility_codes():
    from synth.shards.images import NOT_IN_CROP, OCCLUDED, VISIBLE, keypoint_visibility
    depth = np.full((1, 10, 10), np.inf, np.float32)
    depth[0, :, :5] = 0.0          # a surface at Z = 0 over the left half
    kp3 = np.array([[[0, 0, 0.1], [0, 0, 0.5], [0, 0, 0.5], [0, 0, 0.0]]], np.float32)
    tgt = np.array([[[2.5, 2.5], [2.5, 2.5], [7.5, 2.5], [-0.5, 3.0]]], np.float32)
    vis = keypoint_visibility(kp3, tgt, depth)
    assert vis.dtype == np.uint8
    # under its own surface (0.1 m) / 0.5 m behind it / no surface there / outside the crop
    assert vis.tolist() == [[VISIBLE, OCCLUDED, VISIBLE, NOT_IN_CROP]]
