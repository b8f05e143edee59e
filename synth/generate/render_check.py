"""Render options checked before any work: the modules they need, and a usable background folder."""
import importlib.util
from typing import Optional

from ..config import GenerateConfig
from .errors import GenerateError

#: what each render option imports in the workers (pyrender brings trimesh and PyOpenGL;
#: RGB crops are JPEG-encoded and coloured with OpenCV)
RENDER_MODULES = {"silhouettes": ("pyrender", "trimesh", "OpenGL"),
                  "images": ("pyrender", "trimesh", "OpenGL", "cv2")}


def missing_render_module(cfg: GenerateConfig) -> Optional[str]:
    """The first module the config's render options need that is not installed (None: all are).

    Looked up without importing (``importlib.util.find_spec``), so nothing of GL is loaded
    in the main process before the workers are spawned."""
    wanted = []
    if cfg.silhouettes:
        wanted += RENDER_MODULES["silhouettes"]
    if cfg.images != "none":
        wanted += RENDER_MODULES["images"]
    for name in dict.fromkeys(wanted):
        if importlib.util.find_spec(name) is None:
            return name
    return None


def check_render(cfg: GenerateConfig) -> None:
    """Refuse render options that cannot work before any work starts.

    A module the options need that is not installed: ``ModuleNotFoundError`` (its ``name``
    set, as an import would); anything else: ``GenerateError``."""
    missing = missing_render_module(cfg)
    if missing is not None:
        option = "images=rgb" if cfg.images != "none" else "silhouettes=true"
        raise ModuleNotFoundError(f"{option} needs {missing}, which is not installed (the 'render' extra)",
                                  name=missing)
    if cfg.background_dir is not None and cfg.images == "none":
        raise GenerateError("background_dir is for RGB images: add images=rgb")
    if cfg.background_dir is not None:
        from ..render.appearance import background_images
        try:
            background_images(cfg.background_dir)
        except ValueError as e:
            raise GenerateError(str(e)) from None
