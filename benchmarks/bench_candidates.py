"""The speed-ups tried on the body layer and the shard writer, each timed against what is in
place, in the same run, single-threaded: `python benchmarks/bench_candidates.py`.

Each row: the candidate, its time and the time of the path in place (best of --rounds,
wall clock), and whether its output is bit-identical to the layer's (the generator's
datasets must not change by a byte). Kept: the transform columns summed in place, OpenCV
float16 rounding, raw (direct) chunk writes, sha256 alongside the fsync. Rejected (they
change bits, or gain nothing): forward kinematics in float32, forward kinematics as one 3x4
homogeneous product per run, the transform pass cut into vertex blocks, the transform product
over each vertex's weighted joints only, blend products of 256 bodies, the vertex chunks
written through HDF5's core driver or through a Python file object that merges writes. Also
timed, as a measure and not a candidate: the same chunk writes into a file whose pages are
already in the page cache (what fresh pages cost).
"""
import single_thread  # noqa: F401 - first: one BLAS thread before numpy is imported

# isort: split
import argparse  # noqa: E402
import io  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from smpl_layer import BodyModel, lbs  # noqa: E402
from smpl_layer.lbs import _scratch  # noqa: E402


def best_time(fn, rounds):
    fn()
    best = float("inf")
    for _ in range(rounds):
        c = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - c)
    return best


def write_chunks(ds, h):
    """Each sample of ``h`` into its one-sample chunk of ``ds`` by a raw chunk write, as the
    shard writer writes them."""
    for i in range(len(h)):
        ds.id.write_direct_chunk((i, 0, 0), h[i])


def fk_homogeneous(rotmats, joints, parents, runs):
    """Forward kinematics with [R | t] of each run as one 3x4 product (the translation then sums
    inside the product instead of in a separate add)."""
    B, J = rotmats.shape[:2]
    rel = joints.copy()
    rel[:, 1:] -= joints[:, parents[1:]]
    L = np.zeros((B, J, 4, 4))
    L[:, :, :3, :3] = rotmats
    L[:, :, :3, 3] = rel
    L[:, :, 3, 3] = 1.0
    H = np.empty((B, J, 3, 4))
    H[:, 0] = L[:, 0, :3]
    for idx, par in runs:
        np.matmul(H[:, par], L[:, idx], out=H[:, idx])
    return H[..., 3]


def skin_chunks(B):
    """(s, e, passes): the blend-product chunks of a batch of B bodies and, per chunk, its
    transform passes [(s2, e2), ...], cut as ``lbs.skin`` cuts them."""
    for s in range(0, B, lbs.BATCH_CHUNK):
        e = min(s + lbs.BATCH_CHUNK, B)
        yield s, e, [(s2, min(s2 + lbs.TRANSFORM_CHUNK, e)) for s2 in range(s, e, lbs.TRANSFORM_CHUNK)]


def skin_vertex_blocks(M, Wt, coef, A_stacked, block=2048):
    """``lbs.skin`` with the transform product and its application cut into vertex blocks."""
    B, K = coef.shape
    V = Wt.shape[1]
    out = np.empty((B, V, 3), np.float32)
    for s, e, passes in skin_chunks(B):
        vp = np.matmul(coef[s:e], M[:K]).reshape(e - s, 1, 3, V)
        for s2, e2 in passes:
            for v0 in range(0, V, block):
                v1 = min(v0 + block, V)
                T = np.matmul(A_stacked[12 * s2:12 * e2], Wt[:, v0:v1]).reshape(e2 - s2, 3, 4, v1 - v0)
                T[:, :, :3] *= vp[s2 - s:e2 - s, ..., v0:v1]
                acc = lbs.sum_transform_columns(T)
                for k in range(3):
                    out[s2:e2, v0:v1, k] = acc[:, k]
    return out


def skin_separate_sum(M, Wt, coef, A_stacked):
    """``lbs.skin`` as it was before its sums went in place: the four columns of the transforms
    summed by ``np.sum`` into an array of their own (the same adds in the same order)."""
    B, K = coef.shape
    V = Wt.shape[1]
    out = np.empty((B, V, 3), np.float32)
    for s, e, passes in skin_chunks(B):
        vp = np.matmul(coef[s:e], M[:K], out=_scratch("blend", (e - s, 3 * V))).reshape(e - s, 1, 3, V)
        for s2, e2 in passes:
            T = np.matmul(A_stacked[12 * s2:12 * e2], Wt, out=_scratch("transforms", (12 * (e2 - s2), V)))
            T = T.reshape(e2 - s2, 3, 4, V)
            T[:, :, :3] *= vp[s2 - s:e2 - s]
            acc = np.sum(T, axis=2, out=_scratch("posed", (e2 - s2, 3, V)))
            for k in range(3):
                out[s2:e2, :, k] = acc[:, k]
    return out


def skin_by_weight_groups(M, Wt):
    """``lbs.skin`` with the transform product over the joints a vertex is bound to, not all of them.

    Vertices are reordered by their heaviest joint; each group's product runs over the joints
    with a nonzero weight in it (about 4-5 of 24 for these models), and the posed vertices go
    back to the model's order through ``np.take``. Returns skin(coef, A_stacked) -> (B, V, 3);
    the reordering is precomputed here, as a model would at load.
    """
    J, V = Wt.shape
    heaviest = Wt.argmax(0)
    perm = np.argsort(heaviest, kind="stable")
    inv = np.argsort(perm)
    Wp = Wt[:, perm]
    Mp = np.ascontiguousarray(M.reshape(len(M), 3, V)[:, :, perm].reshape(len(M), 3 * V))
    bounds = np.searchsorted(heaviest[perm], np.arange(J + 1))
    groups = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b > a:
            S = np.nonzero((Wp[:, a:b] != 0).any(1))[0]
            groups.append((a, b, S, np.ascontiguousarray(Wp[S, a:b])))

    def skin(coef, A_stacked):
        B, K = coef.shape
        out = np.empty((B, V, 3), np.float32)
        for s, e, passes in skin_chunks(B):
            vp = np.matmul(coef[s:e], Mp[:K], out=_scratch("blend", (e - s, 3 * V))).reshape(e - s, 1, 3, V)
            for s2, e2 in passes:
                A = A_stacked[12 * s2:12 * e2]
                T = _scratch("transforms", (12 * (e2 - s2), V))
                for a, b, S, Wg in groups:
                    np.matmul(A[:, S], Wg, out=T[:, a:b])
                T = T.reshape(e2 - s2, 3, 4, V)
                T[:, :, :3] *= vp[s2 - s:e2 - s]
                acc = lbs.sum_transform_columns(T)
                back = _scratch("model order", (e2 - s2, V))
                for k in range(3):
                    np.take(acc[:, k], inv, axis=1, out=back)
                    out[s2:e2, :, k] = back
        return out
    return skin


def layer_rows(model, label, rounds):
    rng = np.random.default_rng(1)
    rows = []
    for B in (1, 64):
        pose = rng.normal(0, 0.4, (B, 3 * model.num_joints)).astype(np.float32)
        betas = rng.normal(0, 1, (B, min(10, model.num_betas))).astype(np.float32)
        rot = lbs.pose_to_rotmats(pose, model.num_joints)
        rest = model.rest_joints(betas)
        joints, A = lbs.forward_kinematics(rot, rest, model.parents, model._runs)
        coef = lbs.blend_coefficients(betas, rot if model.posedirs is not None else None)
        M, Wt = model._full.M, model._full.Wt
        ref = lbs.skin(M, Wt, coef, A)
        fk = lambda r=rot, j=rest: lbs.forward_kinematics(r, j, model.parents, model._runs)  # noqa: E731
        r32, j32 = rot.astype(np.float32), rest.astype(np.float32)
        fk32 = lambda: lbs.forward_kinematics(r32, j32, model.parents, model._runs)  # noqa: E731
        j_32, A_32 = fk32()
        t_fk, t_skin = best_time(fk, rounds), best_time(lambda: lbs.skin(M, Wt, coef, A), rounds)  # what is in place
        dev = np.abs(lbs.skin(M, Wt, coef, A_32.astype(np.float32)) - ref).max()
        rows.append((f"{label}, batch {B}: forward kinematics in float32", best_time(fk32, rounds),
                     t_fk, f"no (vertices move up to {dev:.1e} m)"))
        th = best_time(lambda: fk_homogeneous(rot, rest, model.parents, model._runs), rounds)
        same = fk_homogeneous(rot, rest, model.parents, model._runs).tobytes() == np.ascontiguousarray(joints).tobytes()
        rows.append((f"{label}, batch {B}: kinematics as 3x4 products", th, t_fk,
                     "yes" if same else "no (posed joints differ in the last bits)"))
        tb = best_time(lambda: skin_vertex_blocks(M, Wt, coef, A), rounds)
        same = skin_vertex_blocks(M, Wt, coef, A).tobytes() == ref.tobytes()
        rows.append((f"{label}, batch {B}: transform pass in 2048-vertex blocks", tb, t_skin,
                     "yes" if same else "no"))
        grouped = skin_by_weight_groups(M, Wt)
        v = grouped(coef, A)
        differ = v != ref
        rows.append((f"{label}, batch {B}: transform product over each vertex's weighted joints only",
                     best_time(lambda: grouped(coef, A), rounds), t_skin,
                     "yes" if not differ.any() else
                     f"no ({100 * differ.mean():.1f}% of coordinates differ, up to {np.abs(v - ref).max():.1e} m)"))
        same = skin_separate_sum(M, Wt, coef, A).tobytes() == ref.tobytes()
        rows.append((f"{label}, batch {B}: transform columns summed in place (kept) vs into their own array",
                     t_skin, best_time(lambda: skin_separate_sum(M, Wt, coef, A), rounds), "yes" if same else "no"))
    return rows


def blend_chunk_rows(model, label, rounds, bodies=256, sizes=(65, 130)):
    """Blend products of ``bodies`` bodies instead of ``lbs.BATCH_CHUNK`` (BLAS packs the blend
    matrix once per product): timed at ``bodies``, bits checked at batches whose last product
    is one or two rows (a one-row product is a gemv, which rounds differently)."""
    rng = np.random.default_rng(2)

    def operands(B):
        pose = rng.normal(0, 0.4, (B, 3 * model.num_joints)).astype(np.float32)
        betas = rng.normal(0, 1, (B, min(10, model.num_betas))).astype(np.float32)
        rot = lbs.pose_to_rotmats(pose, model.num_joints)
        _, A = lbs.forward_kinematics(rot, model.rest_joints(betas), model.parents, model._runs)
        return lbs.blend_coefficients(betas, rot if model.posedirs is not None else None), A
    M, Wt = model._full.M, model._full.Wt
    same = all(lbs.skin(M, Wt, c, A, batch_chunk=bodies).tobytes() == lbs.skin(M, Wt, c, A).tobytes()
               for c, A in (operands(B) for B in sizes))
    coef, A = operands(bodies)
    t = best_time(lambda: lbs.skin(M, Wt, coef, A, batch_chunk=bodies), rounds)
    t0 = best_time(lambda: lbs.skin(M, Wt, coef, A), rounds)
    return [(f"{label}, batch {bodies}: blend products of {bodies} bodies instead of {lbs.BATCH_CHUNK}", t, t0,
             "yes" if same else f"no (batches {', '.join(map(str, sizes))} differ)")]


class CoalescingFile(io.RawIOBase):
    """A file for h5py's Python file-object driver that merges consecutive writes into one
    ``pwrite`` of up to 4 MB: a 41 kB write costs about twice its share of a large one here,
    the kernel's cost being per call more than per byte."""

    LIMIT = 4 << 20

    def __init__(self, path):
        super().__init__()
        self.fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        self.pos, self.start, self.pending, self.size = 0, 0, bytearray(), 0

    def readable(self):
        return True

    def writable(self):
        return True

    def seekable(self):
        return True

    def seek(self, offset, whence=os.SEEK_SET):
        end = max(self.size, self.start + len(self.pending))
        self.pos = {os.SEEK_SET: 0, os.SEEK_CUR: self.pos, os.SEEK_END: end}[whence] + offset
        return self.pos

    def tell(self):
        return self.pos

    def write(self, b):
        n = memoryview(b).nbytes
        if not (self.pending and self.pos == self.start + len(self.pending)):
            self.flush()
            self.start = self.pos
        self.pending += b
        self.pos += n
        if len(self.pending) >= self.LIMIT:
            self.flush()
        return n

    def readinto(self, b):
        self.flush()
        n = os.preadv(self.fd, [b], self.pos)
        self.pos += n
        return n

    def truncate(self, size=None):
        self.flush()
        size = self.pos if size is None else size
        os.ftruncate(self.fd, size)
        self.size = size
        return size

    def flush(self):
        if self.pending:
            view, done = memoryview(self.pending), 0
            while done < len(view):
                done += os.pwrite(self.fd, view[done:], self.start + done)
            self.size = max(self.size, self.start + len(view))
            self.pending = bytearray()

    def close(self):
        if not self.closed:
            self.flush()
            os.close(self.fd)
        super().close()


def vertex_file_rows(rounds, samples=1024, vertices=6890):
    """A shard's float16 vertex chunks written through other HDF5 file drivers, against the
    default (sec2) driver with raw chunk writes; times include the close, bytes compared."""
    import h5py

    from synth.atomic_io import sha256_file
    h = np.random.default_rng(3).normal(0, 0.5, (samples, vertices, 3)).astype(np.float16)
    d = tempfile.mkdtemp(prefix="bench_cand_")
    path = os.path.join(d, "v.h5")

    def write(how):
        if os.path.exists(path):
            os.remove(path)
        handle = CoalescingFile(path) if how == "file object" else None
        kw = dict(driver="core", backing_store=True, block_size=h.nbytes + (1 << 20)) if how == "core" else {}
        with h5py.File(handle or path, "w", libver=("v110", "v110"), **kw) as f:
            ds = f.create_dataset("vertices", h.shape, dtype="float16", chunks=(1,) + h.shape[1:], track_times=False)
            write_chunks(ds, h)
        if handle is not None:
            handle.close()
        return sha256_file(path)

    def rewrite_in_place():  # same sizes at the same addresses: HDF5 overwrites each chunk where it is
        with h5py.File(path, "r+") as f:
            write_chunks(f["vertices"], h)
        return sha256_file(path)
    try:
        want = write("sec2")
        t0 = best_time(lambda: write("sec2"), rounds)
        rows = []
        for how, what in (("core", "HDF5 core driver (the file built in memory, written at close)"),
                          ("file object", "writes merged by a Python file object (h5py's file-object driver)")):
            same = write(how) == want
            rows.append((f"{samples:,} float16 vertex chunks of {vertices:,} vertices: {what} vs the default driver",
                         best_time(lambda how=how: write(how), rounds), t0,
                         "yes" if same else "no (the file's layout differs)"))
        write("sec2")
        rows.append((f"the same {samples:,} chunk writes into the chunks of the file just written (its pages already"
                     " in the page cache: not a way to write a shard, what fresh pages cost on this machine)",
                     best_time(rewrite_in_place, rounds), t0, "yes" if rewrite_in_place() == want else "no"))
        return rows
    finally:
        shutil.rmtree(d, ignore_errors=True)


def writer_rows(rounds):
    import h5py

    from synth.atomic_io import sha256_file
    from synth.shards.writer import storage_array
    rows = []
    v = np.random.default_rng(0).normal(0, 0.5, (256, 13348, 3)).astype(np.float32)
    t_np = best_time(lambda: v.astype(np.float16), rounds)
    t_cv = best_time(lambda: storage_array(v, np.float16), rounds)
    same = storage_array(v, np.float16).tobytes() == v.astype(np.float16).tobytes()
    rows.append(("256 x 13,348 vertices to float16: OpenCV (kept) vs numpy", t_cv, t_np, "yes" if same else "no"))
    d = tempfile.mkdtemp(prefix="bench_cand_")
    try:
        h = v.astype(np.float16)

        def write(direct):
            with h5py.File(os.path.join(d, "w.h5"), "w", libver=("v110", "v110")) as f:
                ds = f.create_dataset("vertices", h.shape, dtype="float16", chunks=(1,) + h.shape[1:],
                                      track_times=False)
                if direct:
                    write_chunks(ds, h)
                else:
                    ds[...] = h
        rows.append(("256 float16 vertex chunks: raw chunk writes (kept) vs h5py slicing",
                     best_time(lambda: write(True), rounds), best_time(lambda: write(False), rounds), "yes"))
        path = os.path.join(d, "w.h5")

        def fsync():
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

        def alongside():
            th = threading.Thread(target=fsync)
            th.start()
            sha256_file(path)
            th.join()

        def after_write(fn):  # the file freshly written (dirty pages), as at a shard's close
            write(False)
            c = time.perf_counter()
            fn()
            return time.perf_counter() - c
        t_seq = min(after_write(lambda: (fsync(), sha256_file(path))) for _ in range(rounds))
        t_par = min(after_write(alongside) for _ in range(rounds))
        rows.append(("close of a 20 MB shard: sha256 alongside the fsync (kept) vs after it", t_par, t_seq, "yes"))
    finally:
        shutil.rmtree(d, ignore_errors=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    from model_writers import random_model, smplh_parents, write_npz

    from benchmarks.bench_smpl import make_model
    print(f"load average at start {os.getloadavg()[0]:.1f}")
    smpl = make_model(None)[0]
    rows = layer_rows(smpl, "SMPL-sized", args.rounds)
    rows += blend_chunk_rows(smpl, "SMPL-sized", args.rounds)
    d = tempfile.mkdtemp(prefix="bench_cand_")
    try:
        smplh = BodyModel.load(write_npz(Path(d) / "model.npz", random_model(3000, 16, smplh_parents(), seed=5)))
        rows += [r for r in layer_rows(smplh, "SMPL-H 3,000 vertices", args.rounds) if "blocks" in r[0]]
        rows += blend_chunk_rows(smplh, "SMPL-H 3,000 vertices", args.rounds)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    rows += writer_rows(args.rounds)
    rows += vertex_file_rows(args.rounds)
    print("| candidate | candidate ms | in place ms | speed-up | bit-identical |")
    print("|---|---|---|---|---|")
    for name, t, t0, same in rows:
        print(f"| {name} | {1e3 * t:.2f} | {1e3 * t0:.2f} | {t0 / t:.2f}x | {same} |")
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
