"""Write small SMPL-family model files with the key layout and quirks of the real ones.

Random but well-formed: a body-like point cloud, SMPL's kinematic tree, sparse
skinning weights, local non-negative joint regressors, non-zero pose correctives.
The chumpy-style pickle is written the way the official Python 2 files are:
chumpy ``Ch``/``Select`` objects, a ``scipy.sparse.csc`` ``J_regressor``,
numpy arrays reduced through ``numpy.core.multiarray._reconstruct`` with their
raw bytes as latin-1 text, and the uint32 root sentinel in ``kintree_table``.
"""
import copyreg
import io
import pickle
import sys
import types

import numpy as np

SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]


def smplh_parents():
    p = SMPL_PARENTS[:22]
    for wrist in (20, 21):
        for _ in range(5):  # five fingers, three joints each
            base = len(p)
            p += [wrist, base, base + 1]
    return p


def smplx_parents():
    p = SMPL_PARENTS[:22] + [15, 15, 15]  # jaw, eyes
    for wrist in (20, 21):
        for _ in range(5):
            base = len(p)
            p += [wrist, base, base + 1]
    return p


def random_model(num_vertices=1000, num_betas=10, parents=None, seed=0, posedirs=True, num_faces=2000):
    """A dict of arrays in the SMPL key layout (float64, as in the official files)."""
    rng = np.random.default_rng(seed)
    parents = list(SMPL_PARENTS if parents is None else parents)
    J, V = len(parents), num_vertices
    # Joints along a rough body; vertices scattered around them.
    joints = np.zeros((J, 3))
    for j in range(1, J):
        joints[j] = joints[parents[j]] + rng.normal(0, 0.12, 3)
    owner = rng.integers(0, J, V)
    v_template = joints[owner] + rng.normal(0, 0.05, (V, 3))
    # Sparse skinning: each vertex bound to its owner and up to 2 tree neighbours.
    weights = np.zeros((V, J))
    for v in range(V):
        j = owner[v]
        cand = [j] + ([parents[j]] if parents[j] >= 0 else []) + [c for c in range(J) if parents[c] == j][:1]
        w = rng.dirichlet(np.ones(len(cand)))
        weights[v, cand] = w
    J_regressor = np.zeros((J, V))
    for j in range(J):
        near = np.argsort(np.linalg.norm(v_template - joints[j], axis=1))[:8]
        J_regressor[j, near] = rng.dirichlet(np.ones(len(near)))
    out = {
        "v_template": v_template,
        "shapedirs": rng.normal(0, 0.01, (V, 3, num_betas)),
        "J_regressor": J_regressor,
        "weights": weights,
        "kintree_table": np.array([[4294967295] + parents[1:], list(range(J))], dtype=np.int64),
        "f": rng.integers(0, V, (num_faces, 3)).astype(np.uint32),
    }
    if posedirs:
        out["posedirs"] = rng.normal(0, 0.003, (V, 3, 9 * (J - 1)))
    return out


def write_npz(path, model, **extra):
    np.savez(path, **model, **extra)
    return path


# ---- chumpy-style pickle ------------------------------------------------

def _fake_module(name, **classes):
    mod = types.ModuleType(name)
    for cname, cls in classes.items():
        cls.__module__ = name
        cls.__qualname__ = cname
        cls.__name__ = cname
        setattr(mod, cname, cls)
    return mod


class _Ch:  # chumpy.ch.Ch: the array lives in .x
    def __init__(self, x):
        self.x = x
        self._dirty_vars = set()


class _Select:  # chumpy.reordering.Select: a.r.ravel()[idxs].reshape(preferred_shape)
    def __init__(self, a, idxs, preferred_shape):
        self.a = a
        self.idxs = idxs
        self.preferred_shape = preferred_shape


class _csc_matrix:  # scipy.sparse.csc.csc_matrix as pickled by old scipy
    def __init__(self, dense):
        import scipy.sparse
        m = scipy.sparse.csc_matrix(dense)
        self._shape = m.shape
        self.data, self.indices, self.indptr = m.data, m.indices, m.indptr
        self.maxprint = 50
        self.has_sorted_indices = True


def _py2_ndarray_reduce(a):
    """Reduce an array as numpy under Python 2 did: raw bytes as a (latin-1) str."""
    a = np.ascontiguousarray(a)
    _reconstruct = np.zeros(1).__reduce__()[0]  # numpy's own (numpy._core from 2.0, numpy.core before)
    state = (1, a.shape, a.dtype, False, a.tobytes().decode("latin1"))
    return _reconstruct, (np.ndarray, (0,), b"b".decode("latin1")), state


class _Py2Pickler(pickle.Pickler):
    dispatch_table = copyreg.dispatch_table.copy()
    dispatch_table[np.ndarray] = _py2_ndarray_reduce


def write_chumpy_pkl(path, model):
    """Write ``model`` (a dict from random_model) like an official SMPL .pkl."""
    mods = {
        "chumpy": types.ModuleType("chumpy"),
        "chumpy.ch": _fake_module("chumpy.ch", Ch=_Ch),
        "chumpy.reordering": _fake_module("chumpy.reordering", Select=_Select),
        "scipy.sparse.csc": _fake_module("scipy.sparse.csc", csc_matrix=_csc_matrix),
    }
    saved = {k: sys.modules.get(k) for k in mods}
    sys.modules.update(mods)
    try:
        sd = model["shapedirs"]
        V = model["v_template"].shape[0]
        J = model["J_regressor"].shape[0]
        obj = {
            "v_template": _Ch(model["v_template"]),
            # shapedirs as a Select over a flat Ch, as in some official files
            "shapedirs": _Select(_Ch(sd.ravel().copy()), np.arange(sd.size), sd.shape),
            "J_regressor": _csc_matrix(model["J_regressor"]),
            "J_regressor_prior": _csc_matrix(model["J_regressor"]),
            "weights": _Ch(model["weights"]),
            "weights_prior": model["weights"],
            "kintree_table": model["kintree_table"],
            "f": model["f"],
            "J": _Ch(model["J_regressor"] @ model["v_template"]),
            "bs_style": "lbs",
            "bs_type": "lrotmin",
            "vert_sym_idxs": np.arange(V),
            "pose_training_info": {"num_joints": J},
        }
        if "posedirs" in model:
            obj["posedirs"] = _Ch(model["posedirs"])
        buf = io.BytesIO()
        _Py2Pickler(buf, protocol=2).dump(obj)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    # Old pickles name numpy.core (numpy 2 moved it to numpy._core).
    data = buf.getvalue().replace(b"cnumpy._core.multiarray\n", b"cnumpy.core.multiarray\n")  # (numpy 2)
    with open(path, "wb") as f:
        f.write(data)
    return path


def write_plain_pkl(path, model, protocol):
    """Write ``model`` as a Python 3 pickle of plain numpy arrays and a scipy.sparse ``J_regressor``.

    This is what ``pickle.dump`` of a loaded SMPL dict gives (e.g. files re-saved without chumpy);
    at protocol 2 every array's bytes go through ``_codecs.encode(text, 'latin1')``."""
    import scipy.sparse
    obj = dict(model)
    obj["J_regressor"] = scipy.sparse.csc_matrix(model["J_regressor"])
    with open(path, "wb") as f:
        pickle.dump(obj, f, protocol=protocol)
    return path
