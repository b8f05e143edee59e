"""Read the official SMPL-family pickles without chumpy.

The distributed ``.pkl`` files are Python 2 pickles holding chumpy objects
(``chumpy.ch.Ch`` with the array in ``.x``, ``chumpy.reordering.Select`` with
``.a``/``.idxs``) and a scipy.sparse ``J_regressor`` pickled under module paths
that no longer exist (``scipy.sparse.csc``). chumpy itself does not import on
numpy >= 1.24 / Python 3.11, so we substitute stub classes at unpickling time
and turn them into plain numpy arrays afterwards.
"""
import importlib.util
import pickle

import numpy as np
import scipy.sparse


class _ChumpyStub:
    """Stand-in for any chumpy class: keeps the pickled state, nothing else."""

    def __init__(self, *args, **kwargs):
        self._args = args

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2:
            state = {**(state[0] or {}), **(state[1] or {})}
        if isinstance(state, dict):
            self.__dict__.update(state)
        else:
            self.__dict__["_state"] = state


class _SparseStub:
    """Stand-in for scipy.sparse matrices pickled under old module paths."""

    format = None

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2:
            state = {**(state[0] or {}), **(state[1] or {})}
        self.__dict__.update(state)

    def to_scipy(self):
        d = self.__dict__
        shape = tuple(d.get("_shape") or d.get("shape"))
        fmt = type(self).format
        if fmt in ("csc", "csr"):
            cls = scipy.sparse.csc_matrix if fmt == "csc" else scipy.sparse.csr_matrix
            return cls((np.asarray(d["data"]), np.asarray(d["indices"]), np.asarray(d["indptr"])), shape=shape)
        if fmt == "coo":
            ijv = (np.asarray(d["data"]), (np.asarray(d["row"]), np.asarray(d["col"])))
            return scipy.sparse.coo_matrix(ijv, shape=shape)
        raise pickle.UnpicklingError(f"unsupported sparse format {fmt!r}")


def _sparse_stub(fmt):
    return type(f"{fmt}_matrix", (_SparseStub,), {"format": fmt})


_SPARSE_CLASSES = {f"{f}_matrix": _sparse_stub(f) for f in ("csc", "csr", "coo")}


# What a model file's pickle may name besides the chumpy and scipy.sparse stand-ins: numpy
# arrays, dtypes and scalars, and Python's plain data types.  Anything else (a function such
# as os.system, builtins.eval or open) is refused: unpickling it would run code.
_SAFE_GLOBALS = {
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("numpy._core.numeric", "_frombuffer"), ("numpy", "ndarray"), ("numpy", "dtype"),
    ("copyreg", "_reconstructor"), ("builtins", "object"), ("builtins", "set"), ("builtins", "frozenset"),
    ("builtins", "complex"), ("builtins", "slice"), ("builtins", "bytearray"),
}
_PY2_MODULES = {"copy_reg": "copyreg", "__builtin__": "builtins"}
#: where this numpy keeps its core (numpy._core from 2.0, numpy.core before)
_NUMPY_CORE = "numpy._core" if importlib.util.find_spec("numpy._core") is not None else "numpy.core"


def _latin1_encode(text, encoding="utf-8", errors="strict"):  # the defaults of _codecs.encode itself
    """``_codecs.encode`` as Python 3 pickles at protocol 2 use it: array bytes stored as latin-1 text.

    Only that text-to-bytes step is allowed (the codec registry also holds compressors, which a
    model file has no use for)."""
    if encoding.replace("-", "").replace("_", "").lower() not in ("latin1", "iso88591", "l1"):
        raise pickle.UnpicklingError(f"refused: the pickle asks for _codecs.encode with codec {encoding!r}; "
                                     "a model file uses only 'latin1'")
    if not isinstance(text, str):
        raise pickle.UnpicklingError(f"refused: _codecs.encode of a {type(text).__name__}, expected text")
    return text.encode("latin1", errors)


class _CompatUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyStub
        if module.startswith("scipy.sparse") and name in _SPARSE_CLASSES:
            return _SPARSE_CLASSES[name]
        if module.startswith("numpy.core"):
            # numpy 2 moved numpy.core to numpy._core; old pickles name the former.
            module = "numpy._core" + module[len("numpy.core"):]
        module = _PY2_MODULES.get(module, module)
        if (module, name) == ("_codecs", "encode"):
            return _latin1_encode
        if (module, name) not in _SAFE_GLOBALS and not module.startswith("numpy.dtypes"):
            raise pickle.UnpicklingError(f"refused: the pickle asks for {module}.{name}, which a model file "
                                         f"has no reason to hold (loading it could run code)")
        if module.startswith("numpy._core") and _NUMPY_CORE != "numpy._core":
            module = _NUMPY_CORE + module[len("numpy._core"):]  # numpy 1.x: the same functions, old home
        return super().find_class(module, name)


def to_array(obj):
    """Resolve chumpy stubs / sparse stubs / arrays into numpy or scipy.sparse."""
    if isinstance(obj, _SparseStub):
        return obj.to_scipy()
    if isinstance(obj, _ChumpyStub):
        d = obj.__dict__
        if "x" in d:
            return np.asarray(to_array(d["x"]))
        if "a" in d and "idxs" in d:
            base = np.asarray(to_array(d["a"])).ravel()
            out = base[np.asarray(d["idxs"]).ravel()]
            shape = d.get("preferred_shape")
            return out.reshape(shape) if shape is not None else out
        raise pickle.UnpicklingError(f"chumpy object without array data (attributes: {sorted(d)})")
    return obj


def load_pickle(path):
    """Unpickle an SMPL-family model file into a dict of numpy / scipy.sparse values."""
    with open(path, "rb") as f:
        raw = _CompatUnpickler(f, encoding="latin1").load()
    if not isinstance(raw, dict):
        raise pickle.UnpicklingError(f"expected a dict at the top level, found {type(raw).__name__}")
    return {str(k): to_array(v) for k, v in raw.items()}


def load_npz(path):
    """An ``.npz`` model file as a dict of arrays; object arrays go through the same restricted unpickler."""
    out = {}
    with np.load(path, allow_pickle=False) as z:
        for k in z.files:
            try:
                out[k] = z[k]
            except ValueError as e:
                if "allow_pickle" not in str(e):
                    raise
                with z.zip.open(k + ".npy") as f:
                    version = np.lib.format.read_magic(f)
                    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                        np.lib.format.read_array_header_2_0
                    read(f)
                    obj = _CompatUnpickler(f, encoding="latin1").load()
                if isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ():
                    obj = to_array(obj.item())  # e.g. a sparse J_regressor saved from an SMPL pickle
                out[k] = obj
    return out
