"""Silhouettes and depth from the GL renderer against the crop camera and an independent
rasteriser. GL runs in a spawned helper process (render_worker)."""
import mesh_bodies as mb
import numpy as np
import pytest
from raster_reference import project, rasterize
from render_worker import gl_call
from scipy import ndimage

from synth.render import crops as render

# ---- tasks run in the GL process ------------------------------------------------

def _silhouettes(v, f, cam, size):
    return render.render_silhouettes(v, f, cam, size)


def _silhouettes_and_depth(v, f, cam, size):
    return render.render_silhouettes(v, f, cam, size), render.render_depth(v, f, cam, size)


# ---- helpers ---------------------------------------------------------------------

def _box(x0, x1, y0, y1, z=0.3):
    """A flat rectangle at depth z (two triangles, one of them clockwise)."""
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], np.float32)
    return v, np.array([[0, 1, 2], [0, 3, 2]])


def _bodies(n, size, seed=0, radius=0.04):
    rng = np.random.default_rng(seed)
    out = [mb.posed_body(rng, radius=radius) for _ in range(n)]
    faces = out[0][1]
    v = np.stack([o[0] for o in out])
    joints = np.stack([o[2] for o in out])
    cam = np.stack([mb.fit_camera(o[0], size) for o in out])
    # random sub-pixel shifts, so no test hides behind a lucky alignment
    cam[:, 1:] += rng.uniform(-0.5, 0.5, (n, 2)) / cam[:, :1]
    return v, faces, joints, cam


# ---- tests -----------------------------------------------------------------------

def test_rectangle_covers_exactly_the_pixel_centres_inside(rng):
    """An axis-aligned rectangle with fractional edges in a non-square crop: the mask is
    exactly the set of pixel centres (c + .5, r + .5) inside it, and depth is its Z."""
    h, w = 24, 40
    cam = np.array([[10.0, 0.2, -0.1]], np.float32)   # u = 10 (X + 0.2), v = 10 (Y - 0.1)
    # u in [3.3, 17.6] -> columns 3..17 ; v in [5.2, 20.8] -> rows 5..20
    v, f = _box(3.3 / 10 - 0.2, 17.6 / 10 - 0.2, 5.2 / 10 + 0.1, 20.8 / 10 + 0.1, z=0.3)
    mask, depth = gl_call(_silhouettes_and_depth, v[None], f, cam, (h, w))
    expected = np.zeros((h, w), bool)
    expected[5:21, 3:18] = True
    assert mask.shape == (1, h, w) and mask.dtype == bool
    assert np.array_equal(mask[0], expected), np.argwhere(mask[0] != expected)
    np.testing.assert_allclose(depth[0][expected], 0.3, atol=1e-4)
    assert np.isinf(depth[0][~expected]).all()


def test_triangles_match_reference_rasteriser_exactly(rng):
    """Random triangles (both windings, overlapping): identical to pixel-centre sampling,
    except at centres lying on an edge (ties)."""
    h, w = 32, 48
    cam = np.array([[16.0, 1.5, 1.0]], np.float32)
    v = rng.uniform([-1.5, -1.0, -0.5], [1.5, 1.0, 0.5], (30, 3)).astype(np.float32)
    f = rng.integers(0, 30, (12, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    mask, depth = gl_call(_silhouettes_and_depth, v[None], f, cam, (h, w))
    ref_mask, ref_depth, ties = rasterize(project(v, cam[0]), v[:, 2], f, (h, w))
    diff = (mask[0] != ref_mask) & ~ties
    assert not diff.any(), np.argwhere(diff)
    both = mask[0] & ref_mask
    np.testing.assert_allclose(depth[0][both], ref_depth[both], atol=2e-3)


@pytest.mark.parametrize("size", [(96, 128), (128, 96)])
def test_body_masks_match_independent_rasterisation(size):
    """Area and bounding box of closed capsule bodies against the numpy rasteriser; any
    disagreement lies within one pixel of the reference silhouette's border."""
    v, f, _, cam = _bodies(3, size, seed=1)
    masks, depth = gl_call(_silhouettes_and_depth, v, f, cam, size)
    for i in range(len(v)):
        ref, ref_depth, _ = rasterize(project(v[i], cam[i]), v[i, :, 2], f, size)
        border = ndimage.binary_dilation(ref) & ~ndimage.binary_erosion(ref)
        diff = masks[i] != ref
        assert not (diff & ~border).any()
        assert abs(int(masks[i].sum()) - int(ref.sum())) <= max(2, 0.01 * border.sum())
        rows, cols = np.nonzero(masks[i])
        rrows, rcols = np.nonzero(ref)
        for a, b in ((rows.min(), rrows.min()), (rows.max(), rrows.max()),
                     (cols.min(), rcols.min()), (cols.max(), rcols.max())):
            assert abs(int(a) - int(b)) <= 1
        inner = ndimage.binary_erosion(masks[i] & ref, iterations=2)
        np.testing.assert_allclose(depth[i][inner], ref_depth[inner], atol=5e-3)


def _silhouettes_by_winding(v, f, cam, size):
    from synth.render.crops import _is_closed_and_consistent
    return (_is_closed_and_consistent(f), render.render_silhouettes(v, f, cam, size),
            render.render_silhouettes(v, f[:, ::-1].copy(), cam, size),
            render.render_silhouettes(v, np.concatenate([f, f[:7]]), cam, size))  # not closed any more


def test_closed_meshes_drawn_once_whatever_their_winding():
    size = (64, 80)
    v, f, _, cam = _bodies(2, size, seed=4)
    closed, outward, inward, doubled = gl_call(_silhouettes_by_winding, v, f, cam, size)
    assert closed and outward.any()
    assert np.array_equal(outward, inward) and np.array_equal(outward, doubled)


def test_projected_keypoints_lie_inside_the_silhouette():
    """Every joint lies on a capsule's axis: its projection u = s (X + tx), v = s (Y + ty)
    is inside the mask, at least (inscribed radius - 1) px from its edge."""
    size = (120, 100)
    radius = 0.07
    v, f, joints, cam = _bodies(4, size, seed=2, radius=radius)
    masks = gl_call(_silhouettes, v, f, cam, size)
    for i in range(len(v)):
        uv = project(joints[i], cam[i])
        inside_distance = ndimage.distance_transform_edt(masks[i])
        cols = np.floor(uv[:, 0]).astype(int)
        rows = np.floor(uv[:, 1]).astype(int)
        assert masks[i][rows, cols].all()
        r_px = radius * np.cos(np.pi / 10) * cam[i, 0]  # capsules are 10-gons
        assert r_px > 3
        assert (inside_distance[rows, cols] >= r_px - 1.0).all(), (inside_distance[rows, cols], r_px)
        # a mirrored image (a y-up or x-flipped convention) would miss off-centre limbs
        mirrored = masks[i][::-1, ::-1][rows, cols]
        assert not mirrored.all()


def test_input_validation():
    v = np.zeros((2, 4, 3), np.float32)
    f = np.array([[0, 1, 2]])
    cam = np.array([[10, 0, 0], [10, 0, 0]], np.float32)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        render.render_silhouettes(v, f, cam[:1], 16)
    with pytest.raises(ValueError, match="positive"):
        render.render_silhouettes(v, f, cam * [-1, 1, 1], 16)
    with pytest.raises(ValueError, match="faces index"):
        render.render_silhouettes(v, f + 3, cam, 16)
    with pytest.raises(ValueError, match="finite"):
        render.render_silhouettes(v * np.nan, f, cam, 16)
    with pytest.raises(ValueError, match="crop size"):
        render.render_silhouettes(v, f, cam, (0, 16))
