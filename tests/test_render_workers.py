"""One renderer per process: spawned workers render the same masks as one process, and a
child forked after GL was created gets a clear error instead of hanging."""
import multiprocessing as mp

import mesh_bodies as mb
import numpy as np
from render_worker import gl_call

from synth.render import crops as render

SIZE = (64, 48)


def _batch(seed=3, n=4):
    rng = np.random.default_rng(seed)
    bodies = [mb.posed_body(rng) for _ in range(n)]
    v = np.stack([b[0] for b in bodies])
    cam = np.stack([mb.fit_camera(b[0], SIZE) for b in bodies])
    return v, bodies[0][1], cam


def _render_part(args):
    v, f, cam = args
    from synth.render import gl_context
    masks = render.render_silhouettes(v, f, cam, SIZE)
    return masks, gl_context.has_renderer()


def _render_in_spawned_workers(v, f, cam):
    with mp.get_context("spawn").Pool(2) as pool:
        parts = pool.map(_render_part, [(v[:2], f, cam[:2]), (v[2:], f, cam[2:])])
    return np.concatenate([p[0] for p in parts]), [p[1] for p in parts]


def _fork_after_gl(v, f, cam):
    """Runs in the GL helper process: render, then fork a child that tries to render."""
    import os
    import signal
    import time
    render.render_silhouettes(v[:1], f, cam[:1], SIZE)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        try:
            render.render_silhouettes(v[:1], f, cam[:1], SIZE)
            msg = "rendered"
        except render.RenderError as e:
            msg = "RenderError: " + str(e)
        os.write(w, msg.encode())
        os._exit(0)
    os.close(w)
    deadline = time.time() + 30
    while time.time() < deadline:
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.05)
    else:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        return "hung"
    with os.fdopen(r, "rb") as fh:
        return fh.read().decode()


def test_two_spawned_workers_match_one_process():
    v, f, cam = _batch()
    single = gl_call(render.render_silhouettes, v, f, cam, SIZE)
    workers, created = _render_in_spawned_workers(v, f, cam)
    assert created == [True, True]
    assert single.shape == (4,) + SIZE and single.any(axis=(1, 2)).all()
    assert np.array_equal(workers, single)


def test_forked_child_after_gl_gets_a_clear_error():
    v, f, cam = _batch(n=1)
    outcome = gl_call(_fork_after_gl, v, f, cam)
    assert outcome.startswith("RenderError") and "spawn" in outcome, outcome
