"""Skeleton edges and body sides of the keypoint sets, for drawing."""
SMPL24_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]

EDGES = {
    "coco17": [(15, 13), (13, 11), (16, 14), (14, 12), (11, 12), (5, 11), (6, 12), (5, 6), (5, 7),
               (6, 8), (7, 9), (8, 10), (1, 2), (0, 1), (0, 2), (1, 3), (2, 4), (3, 5), (4, 6)],
    "smpl24": [(p, j) for j, p in enumerate(SMPL24_PARENTS) if p >= 0],
    # pelvis, r_hip, r_knee, r_ankle, l_hip, l_knee, l_ankle, spine, thorax, neck, head,
    # l_shoulder, l_elbow, l_wrist, r_shoulder, r_elbow, r_wrist
    "h36m17": [(0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6), (0, 7), (7, 8), (8, 9), (9, 10),
               (8, 11), (11, 12), (12, 13), (8, 14), (14, 15), (15, 16)],
}
SIZES = {"coco17": 17, "smpl24": 24, "h36m17": 17}


def edges(keypoint_set, num_keypoints):
    """Edges of a known set with the expected count; [] otherwise (points only)."""
    if SIZES.get(keypoint_set) != num_keypoints:
        return []
    return EDGES[keypoint_set]


def side(name):
    """'left' | 'right' | 'centre' from a keypoint name (L_hip, left_knee, lwrist, ...)."""
    n = str(name).lower()
    if n.startswith(("l_", "left", "l.")) or n in ("lhip", "lknee", "lankle", "lshoulder", "lelbow", "lwrist"):
        return "left"
    if n.startswith(("r_", "right", "r.")) or n in ("rhip", "rknee", "rankle", "rshoulder", "relbow", "rwrist"):
        return "right"
    return "centre"
