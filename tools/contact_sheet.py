"""Contact sheets of shard samples: keypoints, silhouette, shaded mesh (front, side), image.

A sample is a dict with ``keypoints_2d`` (K, 3) input x, y, visibility; ``keypoints_2d_target``
(K, 2); optional ``silhouette`` (H, W) bool, ``vertices`` (V, 3) and ``camera`` (3,),
``keypoints_3d`` (K, 3), ``image`` (H, W, 3) uint8 RGB; and ``caption``. Panels are drawn
with OpenCV at ``panel`` pixels per side; meshes are rendered with ``synth.render``.
"""
import cv2
import numpy as np

from tools import skeletons

COLOURS = {"left": (70, 150, 255), "right": (255, 110, 70), "centre": (90, 220, 90)}  # RGB
INPUT_COLOUR = (255, 40, 200)
DROPPED_COLOUR = (255, 200, 0)
CAPTION_H = 18
HEADER_H = 20
GAP = 4
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img, text, org, colour=(20, 20, 20), scale=0.4):
    cv2.putText(img, text, org, FONT, scale, colour, 1, cv2.LINE_AA)


def _fit(text, width, scale=0.4):
    """``text`` shortened from the left ("...") to fit ``width`` pixels."""
    text = str(text)
    while len(text) > 4 and cv2.getTextSize(text, FONT, scale, 1)[0][0] > width - 6:
        text = "..." + text[4:]
    return text


def _pt(xy, k):
    return int(round(xy[0] * k * 16)), int(round(xy[1] * k * 16))  # 4 fractional bits


def draw_skeleton(img, target, names, keypoint_set, crop, thickness=1):
    """Target 2D skeleton (lines and points) over ``img`` (panel pixels, RGB uint8)."""
    k = img.shape[0] / crop
    sides = [skeletons.side(n) for n in names] if names is not None else ["centre"] * len(target)
    for a, b in skeletons.edges(keypoint_set, len(target)):
        colour = COLOURS[sides[b] if sides[b] != "centre" else sides[a]]
        cv2.line(img, _pt(target[a], k), _pt(target[b], k), colour, thickness, cv2.LINE_AA, shift=4)
    for j, p in enumerate(target):
        cv2.circle(img, _pt(p, k), int(2 * 16), COLOURS[sides[j]], -1, cv2.LINE_AA, shift=4)
    return img


def draw_inputs(img, keypoints, target, crop):
    """Input keypoints (magenta dots); dropped ones (visibility 0) as yellow crosses at
    their target position."""
    k = img.shape[0] / crop
    for p, t in zip(keypoints, target):
        if p[2] > 0:
            cv2.circle(img, _pt(p[:2], k), int(1.5 * 16), INPUT_COLOUR, -1, cv2.LINE_AA, shift=4)
        else:
            x, y = _pt(t, k)
            d = 4 * 16
            cv2.line(img, (x - d, y - d), (x + d, y + d), DROPPED_COLOUR, 1, cv2.LINE_AA, shift=4)
            cv2.line(img, (x - d, y + d), (x + d, y - d), DROPPED_COLOUR, 1, cv2.LINE_AA, shift=4)
    return img


def _resize(img, panel):
    if img.shape[0] == panel and img.shape[1] == panel:
        return img.copy()
    interp = cv2.INTER_AREA if img.shape[0] > panel else cv2.INTER_NEAREST
    return cv2.resize(img, (panel, panel), interpolation=interp)


def side_view(vertices, camera, crop):
    """Vertices turned 90 degrees about the vertical image axis through the pelvis (the
    body seen from the side), and a camera that centres them horizontally at the same
    scale and height."""
    v = np.asarray(vertices, np.float64)
    rotated = np.stack([v[:, 2], v[:, 1], -v[:, 0]], axis=1)
    s, _, ty = (float(x) for x in camera)
    mid = 0.5 * (rotated[:, 0].min() + rotated[:, 0].max())
    return rotated.astype(np.float32), np.array([s, crop / (2 * s) - mid, ty], np.float32)


def sample_panels(sample, columns, names, keypoint_set, crop, panel, faces=None):
    """One panel (panel, panel, 3) uint8 per requested column."""
    from synth.render import crops as render
    target = np.asarray(sample["keypoints_2d_target"], np.float64)
    out = []
    for col in columns:
        if col == "keypoints":
            img = np.full((panel, panel, 3), 45, np.uint8)
            draw_skeleton(img, target, names, keypoint_set, crop)
            draw_inputs(img, np.asarray(sample["keypoints_2d"], np.float64), target, crop)
        elif col == "silhouette":
            m = sample.get("silhouette")
            if m is None and sample.get("vertices") is not None and faces is not None:
                m = render.render_silhouettes(sample["vertices"][None], faces, sample["camera"][None], crop)[0]
            img = np.full((crop, crop, 3), 30, np.uint8)
            if m is not None:
                img[m] = (200, 200, 200)
            img = _resize(img, panel)
            draw_skeleton(img, target, names, keypoint_set, crop)
        elif col in ("mesh", "side"):
            v = sample.get("vertices")
            if v is None or faces is None:
                img = np.full((panel, panel, 3), 235, np.uint8)
                _text(img, "no vertices", (6, panel // 2))
            elif col == "mesh":
                img = _resize(render.render_shaded(v[None], faces, sample["camera"][None], crop)[0], panel)
            else:
                v2, cam2 = side_view(v, sample["camera"], crop)
                img = _resize(render.render_shaded(v2[None], faces, cam2[None], crop)[0], panel)
                kp3 = sample.get("keypoints_3d")
                if kp3 is not None:
                    k2, _ = side_view(kp3, sample["camera"], crop)
                    uv = cam2[0] * (k2[:, :2] + cam2[1:])
                    for p in uv:
                        cv2.circle(img, _pt(p, panel / crop), int(1.5 * 16), (220, 60, 60), -1,
                                   cv2.LINE_AA, shift=4)
        elif col == "image":
            img = sample.get("image")
            img = np.full((panel, panel, 3), 235, np.uint8) if img is None else _resize(img, panel)
        else:
            raise ValueError(f"unknown column {col!r}")
        out.append(img)
    return out


HEADERS = {"keypoints": "input (dots, x: dropped) + target", "silhouette": "silhouette",
           "mesh": "mesh (camera)", "side": "mesh (side)", "image": "image"}


def sheet(samples, columns, names, keypoint_set, crop, panel=224, faces=None, title=None):
    """All samples as rows of panels with a caption above each row -> (H, W, 3) uint8 RGB."""
    ncol = len(columns)
    width = ncol * panel + (ncol + 1) * GAP
    row_h = CAPTION_H + panel + GAP
    top = HEADER_H * (2 if title else 1)
    height = top + GAP + len(samples) * row_h
    img = np.full((height, width, 3), 255, np.uint8)
    if title:
        _text(img, _fit(title, width), (GAP + 2, HEADER_H - 6), (90, 90, 90))
    for c, col in enumerate(columns):
        _text(img, _fit(HEADERS[col] if panel >= 200 else col, panel),
              (GAP + c * (panel + GAP) + 2, top - 6))
    for r, s in enumerate(samples):
        y = top + GAP + r * row_h
        _text(img, _fit(s.get("caption", ""), width), (GAP + 2, y + CAPTION_H - 5))
        for c, p in enumerate(sample_panels(s, columns, names, keypoint_set, crop, panel, faces)):
            x = GAP + c * (panel + GAP)
            img[y + CAPTION_H:y + CAPTION_H + panel, x:x + panel] = p
    return img


def frame_strip(sample, columns, names, keypoint_set, crop, panel=224, faces=None):
    """One animation frame: the sample's panels side by side under its caption."""
    return sheet([sample], columns, names, keypoint_set, crop, panel, faces)
