"""Run GL work in one spawned helper process, so the pytest process never holds a GL
context (a process that forks after creating one hangs its children, and other tests
fork). ``gl_call(fn, *args)`` runs ``fn`` there; it skips the calling test with the
reason when EGL cannot initialise on this machine.
"""
import atexit
import multiprocessing as mp
import os

import pytest

_pool = None
_probe = None


def _gl_probe():
    from synth.render.gl_context import RenderError, gl_info
    try:
        return True, "%s | %s" % gl_info()
    except RenderError as e:
        return False, str(e)


def _close():
    if _pool is not None:
        _pool.terminate()
        _pool.join()


def gl_call(fn, *args, **kwargs):
    global _pool, _probe
    if _pool is None:
        _pool = mp.get_context("spawn").Pool(1)
        atexit.register(_close)
        _probe = _pool.apply(_gl_probe)
    ok, info = _probe
    if not ok:
        if os.environ.get("XFORMER_REQUIRE_GL"):
            pytest.fail(f"offscreen GL is required (XFORMER_REQUIRE_GL) but unavailable: {info}")
        pytest.skip(f"offscreen GL (EGL) cannot initialise here: {info}")
    return _pool.apply(fn, args, kwargs)
