"""One offscreen pyrender renderer per process, created lazily, headless (EGL).

Rules this module enforces (see docs/rendering.md):

- ``PYOPENGL_PLATFORM`` defaults to ``egl`` and is set before pyrender/OpenGL are
  imported; with Mesa this is llvmpipe on a CPU-only machine, a GPU's EGL otherwise
  (``EGL_DEVICE_ID`` picks the device).
- pyrender still uses ``np.infty`` (removed in numpy 2): it is restored before import.
- The renderer is created on first use, never at import time, and kept for the life
  of the process: deleting an EGL renderer tears down the display its siblings use.
- A process forked after it created a GL context hangs when it touches GL. A child
  forked from such a process gets a clear ``RuntimeError`` instead; use the ``spawn``
  start method, or fork before anything renders.
- pyrender's offscreen framebuffer uses 4x multisampling and resolves depth by
  picking one sample, which moves mask edges off the pixel centres. Masks and depth
  are rendered with ``samples=0`` (one sample at each pixel centre, exactly the
  convention of docs/conventions.md); RGB images use 4x MSAA, whose resolved colour
  and coverage are centred on the pixel centre.
"""
import os
import types
from typing import TYPE_CHECKING, Tuple

if TYPE_CHECKING:  # importing pyrender sets up GL: only ``import_pyrender`` may do it
    import pyrender

_state = {"renderer": None, "pid": None, "samples": 4, "forked_from": None}
_pyrender = None


class RenderError(RuntimeError):
    """Offscreen rendering is not available in this process (with the reason)."""


def _after_fork_in_child():
    r = _state["renderer"]
    if r is not None:
        # Never let the inherited object touch GL (its __del__ would): drop its handles.
        r._renderer = None
        r._platform = None
        _state["forked_from"] = _state["pid"]
        _state["renderer"] = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def import_pyrender() -> types.ModuleType:
    """Import pyrender for headless use (platform, numpy-2 and multisampling fixes)."""
    global _pyrender
    if _pyrender is not None:
        return _pyrender
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import numpy as np
    if not hasattr(np, "infty"):
        np.infty = np.inf
    try:
        import pyrender
        import pyrender.renderer as pyrender_renderer
    except Exception as e:  # missing package, missing libEGL, ...
        raise RenderError(
            f"cannot import pyrender with PYOPENGL_PLATFORM={os.environ['PYOPENGL_PLATFORM']}: "
            f"{type(e).__name__}: {e}. Install the 'render' extra (pip install 'xformer-mocap[render]') "
            "and the system EGL/Mesa libraries (Debian/Ubuntu: libegl1 libgl1 libegl-mesa0 "
            "libgl1-mesa-dri libgbm1).") from e

    original = pyrender_renderer.glRenderbufferStorageMultisample

    def storage_multisample(target, samples, internal_format, width, height):
        return original(target, _state["samples"], internal_format, width, height)

    pyrender_renderer.glRenderbufferStorageMultisample = storage_multisample
    _pyrender = pyrender
    return pyrender


def get_renderer(width: int, height: int, samples: int) -> "pyrender.OffscreenRenderer":
    """This process's ``pyrender.OffscreenRenderer`` sized (width, height) with ``samples``
    per pixel (0: exact pixel-centre sampling; 4: antialiased colour)."""
    if _state["forked_from"] is not None:
        raise RenderError(
            f"process {os.getpid()} was forked from process {_state['forked_from']} after that "
            "process had created a GL context; GL would hang here. Start rendering workers "
            "with the 'spawn' start method, or fork them before the parent renders anything.")
    pyrender = import_pyrender()
    r = _state["renderer"]
    if r is None:
        try:
            r = pyrender.OffscreenRenderer(int(width), int(height))
        except Exception as e:
            raise RenderError(
                f"cannot create an offscreen GL context (PYOPENGL_PLATFORM="
                f"{os.environ.get('PYOPENGL_PLATFORM')}): {type(e).__name__}: {e}") from e
        _state["renderer"], _state["pid"] = r, os.getpid()
    if samples != _state["samples"]:
        # The multisample storage is created with the framebuffer: rebuild it.
        _state["samples"] = samples
        if r._renderer is not None:
            r._platform.make_current()
            r._renderer._delete_main_framebuffer()
            r._platform.make_uncurrent()
    r.viewport_width, r.viewport_height = int(width), int(height)
    return r


def has_renderer() -> bool:
    """Whether this process has created its GL context already."""
    return _state["renderer"] is not None


def gl_info() -> Tuple[str, str]:
    """(renderer, version) strings of this process's GL context (creates it if needed)."""
    r = get_renderer(8, 8, _state["samples"])
    from OpenGL import GL
    r._platform.make_current()
    try:
        return GL.glGetString(GL.GL_RENDERER).decode(), GL.glGetString(GL.GL_VERSION).decode()
    finally:
        r._platform.make_uncurrent()
