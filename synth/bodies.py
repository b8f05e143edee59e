"""Body models for generation: one per gender where the model provides them, plus the keypoint set."""
import os
from dataclasses import dataclass
from typing import Dict, Optional

from smpl_layer import BodyModel, BodyModelError


@dataclass
class Bodies:
    models: Dict[str, BodyModel]   # gender -> model; missing genders fall back to neutral
    keypoints: str
    is_open: bool

    @property
    def neutral(self) -> BodyModel:
        return self.models["neutral"]

    def for_gender(self, gender: str) -> BodyModel:
        return self.models.get(gender, self.models["neutral"])

    def describe(self) -> Dict[str, Dict[str, str]]:
        """JSON-able {gender: {name, sha256}} of the distinct models used."""
        return {g: {"name": m.name, "sha256": m.sha256, "file": os.path.basename(m.path)}
                for g, m in sorted(self.models.items())}


def load_bodies(spec: str, gendered: bool = True, keypoints: str = "coco17",
                regressor: Optional[str] = None) -> Bodies:
    """Load the model(s) of ``spec`` ("open", a file, or a folder) and check the keypoint set.

    Raises BodyModelError (with the file named) when a model or the keypoint set is unusable.
    """
    spec = str(spec)
    is_open = spec.startswith("open")
    models = {"neutral": BodyModel.load(spec)}
    if gendered and (is_open and spec in ("open", "open-neutral") or os.path.isdir(spec)):
        for g in ("male", "female"):
            try:
                models[g] = BodyModel.load(f"open-{g}" if is_open else spec, gender=None if is_open else g)
            except BodyModelError:
                pass  # this gender is not provided: the neutral model stands in
    for g, m in models.items():
        if m.model_type != "smpl":
            raise BodyModelError(f"{m.path}: the generator poses SMPL (24-joint) bodies; this is a "
                                 f"{m.model_type} model with {m.num_joints} joints")
        if regressor is not None:  # the user's regressor wins over one stored in the file
            try:
                m.add_keypoint_set(keypoints, regressor)
            except ValueError as e:
                raise BodyModelError(str(e)) from e
        elif keypoints not in m.keypoint_sets:
            hint = " (pass a (K, V) regressor .npy with body.keypoint_regressor=FILE.npy)"
            raise BodyModelError(f"{m.path}: keypoint set {keypoints!r} is not in the model file{hint}")
    return Bodies(models, keypoints, is_open)
