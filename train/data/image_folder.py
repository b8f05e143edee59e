"""Find a person's image in a user's folder from what a keypoint file says about it.

By the file name the keypoint file gives (COCO annotations), else by the image id:
a file whose name without extension equals the id (OpenPose names files after the
image), or, for integer ids, a numeric name of that value (COCO's
``000000000139.jpg`` is image 139).  The folder is listed once.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional, Union

__all__ = ["ImageFolder", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")


class ImageFolder:
    def __init__(self, root):
        self.root = Path(root)
        if not self.root.is_dir():
            raise OSError(f"{self.root}: not a folder of images")
        self.by_stem: Dict[str, Path] = {}
        self.by_number: Dict[int, Path] = {}
        for p in sorted(self.root.rglob("*")):
            if p.suffix.lower() not in IMAGE_SUFFIXES or not p.is_file():
                continue
            self.by_stem.setdefault(p.stem, p)
            if p.stem.isdigit():
                self.by_number.setdefault(int(p.stem), p)

    def find(self, image_id: Union[int, str], file_name: str = "") -> Optional[Path]:
        if file_name:
            cand = self.root / file_name
            if cand.is_file():
                return cand
            hit = self.by_stem.get(Path(file_name).stem)
            if hit is not None:
                return hit
        if isinstance(image_id, int):
            return self.by_number.get(image_id) or self.by_stem.get(str(image_id))
        hit = self.by_stem.get(str(image_id))
        if hit is None and str(image_id).isdigit():
            hit = self.by_number.get(int(image_id))
        return hit
