"""Skeleton maps: which BVH joint drives each SMPL joint, the file's units and axes.

Built in for the three CMU BVH releases (cgspeed, B. Hahne): ``cmu-mb``
(MotionBuilder-friendly), ``cmu-3dsmax`` and ``cmu-daz``, and ``smpl``: the body
model's own skeleton with SMPL's joint names, centimetres, y up, facing +z (what
``xformer predict --sequence --export bvh`` writes); ``auto`` picks the one whose
joint names a file has. Any other rig through a YAML file::

    name: my-rig
    units: 0.01            # metres per BVH unit, or auto (from the rig's height)
    joints:                # SMPL joint name (smpl_layer's SMPL_JOINTS) -> BVH joint name
      pelvis: Hips
      L_hip: UpperLeg_L
      L_knee: LowerLeg_L
      # ... SMPL joints left out follow their parent rigidly
    up: y                  # optional: x, y, z, -x, -y or -z (default: detected)
    forward: z             # optional: the way the body faces (default: detected)

SMPL joints left out follow their parent rigidly; ``pelvis`` is required.
"""
import os
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Union

from smpl_layer import SMPL_JOINTS

from .reader import BvhError

AXES = ("x", "y", "z", "-x", "-y", "-z")
YAML_KEYS = ("name", "units", "joints", "up", "forward")
CMU_UNIT = 0.056444  # metres per unit of the CMU releases: (1 / 0.45) * 2.54 / 100 (CMU's FAQ)


@dataclass
class SkeletonMap:
    name: str
    joints: Dict[str, str]          # SMPL joint name -> BVH joint name
    units: Optional[float] = None   # metres per BVH unit; None: from the rig's height
    up: Optional[str] = None        # world axis pointing up, e.g. "y" or "-z"; None: detected
    forward: Optional[str] = None   # world axis the rest body faces; None: detected
    origin: str = "built-in"        # where the map came from (a YAML path for user maps)

    def describe(self) -> Dict[str, object]:
        return {"name": self.name, "origin": self.origin, "joints": dict(self.joints), "units": self.units,
                "up": self.up, "forward": self.forward}


def _sides(pairs):
    """{SMPL name: BVH name} from (smpl suffix, left BVH name, right BVH name) triples."""
    out = {}
    for smpl, left, right in pairs:
        out[f"L_{smpl}"] = left
        out[f"R_{smpl}"] = right
    return out


BUILTIN = {
    "cmu-mb": SkeletonMap("cmu-mb", {
        "pelvis": "Hips", "spine1": "Spine", "spine3": "Spine1", "neck": "Neck1", "head": "Head",
        **_sides([("hip", "LeftUpLeg", "RightUpLeg"), ("knee", "LeftLeg", "RightLeg"),
                  ("ankle", "LeftFoot", "RightFoot"), ("foot", "LeftToeBase", "RightToeBase"),
                  ("collar", "LeftShoulder", "RightShoulder"), ("shoulder", "LeftArm", "RightArm"),
                  ("elbow", "LeftForeArm", "RightForeArm"), ("wrist", "LeftHand", "RightHand"),
                  ("hand", "LeftFingerBase", "RightFingerBase")])}, CMU_UNIT, "y", "z"),
    "cmu-3dsmax": SkeletonMap("cmu-3dsmax", {
        "pelvis": "Hips", "spine1": "Chest", "spine3": "Chest2", "neck": "Neck", "head": "Head",
        **_sides([("hip", "LeftHip", "RightHip"), ("knee", "LeftKnee", "RightKnee"),
                  ("ankle", "LeftAnkle", "RightAnkle"), ("foot", "LeftToe", "RightToe"),
                  ("collar", "LeftCollar", "RightCollar"), ("shoulder", "LeftShoulder", "RightShoulder"),
                  ("elbow", "LeftElbow", "RightElbow"), ("wrist", "LeftWrist", "RightWrist"),
                  ("hand", "lhand", "rhand")])}),
    "cmu-daz": SkeletonMap("cmu-daz", {
        "pelvis": "hip", "spine1": "abdomen", "spine3": "chest", "neck": "neck", "head": "head",
        **_sides([("hip", "lThigh", "rThigh"), ("knee", "lShin", "rShin"), ("ankle", "lFoot", "rFoot"),
                  ("collar", "lCollar", "rCollar"), ("shoulder", "lShldr", "rShldr"),
                  ("elbow", "lForeArm", "rForeArm"), ("wrist", "lHand", "rHand")])}),
    "smpl": SkeletonMap("smpl", {name: name for name in SMPL_JOINTS}, 0.01, "y", "z"),
}


def parse_axis(value: object, where: str) -> str:
    """"y", "+Y", "-z" ... -> canonical "y" / "-z"; raises BvhError naming ``where``."""
    text = str(value).strip().lower().lstrip("+")
    if text not in AXES:
        raise BvhError(f"{where}: expected one of {', '.join(AXES)}, found {value!r}")
    return text


def load_yaml_map(path: str) -> SkeletonMap:
    """Read and check a YAML skeleton map; errors name the file and the key."""
    import yaml
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise BvhError(f"{path}: cannot read the skeleton map ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise BvhError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise BvhError(f"{path}: a skeleton map is a mapping with keys {', '.join(YAML_KEYS)}")
    unknown = [k for k in data if k not in YAML_KEYS]
    if unknown:
        raise BvhError(f"{path}: unknown key {unknown[0]!r}; a skeleton map has {', '.join(YAML_KEYS)}")
    joints = data.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise BvhError(f"{path}: key 'joints': expected a mapping of SMPL joint names to BVH joint names")
    out = {}
    for smpl, name in joints.items():
        if smpl not in SMPL_JOINTS:
            raise BvhError(f"{path}: key 'joints.{smpl}': not an SMPL joint; known: {', '.join(SMPL_JOINTS)}")
        if not isinstance(name, str) or not name.strip():
            raise BvhError(f"{path}: key 'joints.{smpl}': expected a BVH joint name, found {name!r}")
        out[smpl] = name.strip()
    if "pelvis" not in out:
        raise BvhError(f"{path}: key 'joints': 'pelvis' must be mapped (the root of the SMPL body)")
    units = data.get("units", "auto")
    if isinstance(units, str) and units.strip().lower() == "auto":
        units = None
    elif isinstance(units, bool) or not isinstance(units, (int, float)) or not units > 0:
        raise BvhError(f"{path}: key 'units': expected metres per BVH unit (a number > 0) or auto, found {units!r}")
    up = None if data.get("up") is None else parse_axis(data["up"], f"{path}: key 'up'")
    fwd = None if data.get("forward") is None else parse_axis(data["forward"], f"{path}: key 'forward'")
    if up is not None and fwd is not None and up[-1] == fwd[-1]:
        raise BvhError(f"{path}: keys 'up' and 'forward' must be different axes, found {up} and {fwd}")
    name = str(data.get("name") or os.path.splitext(os.path.basename(path))[0])
    return SkeletonMap(name, out, None if units is None else float(units), up, fwd, os.path.abspath(path))


def skeleton_spec(spec: Union[str, SkeletonMap]) -> Union[str, SkeletonMap]:
    """A skeleton choice (``source.bvh_skeleton``) -> "auto" or a SkeletonMap (built-in name or YAML path)."""
    if isinstance(spec, SkeletonMap):
        return spec
    spec = str(spec)
    if spec == "auto":
        return spec
    if spec in BUILTIN:
        return BUILTIN[spec]
    if spec.endswith((".yaml", ".yml")):
        return load_yaml_map(spec)
    raise BvhError(f"skeleton {spec!r}: expected auto, {', '.join(BUILTIN)} or a .yaml skeleton map")


def detect(path: str, names: Iterable[str]) -> SkeletonMap:
    """The built-in map whose BVH joint names all appear in ``names``."""
    have = set(names)
    for m in BUILTIN.values():
        if set(m.joints.values()) <= have:
            return m
    raise BvhError(f"{path}: the joint names ({', '.join(list(names)[:6])}, ...) match no built-in skeleton "
                   f"map ({', '.join(BUILTIN)}); pass a YAML skeleton map (source.bvh_skeleton=FILE.yaml)")


def resolve(spec: Union[str, SkeletonMap], path: str, names: Iterable[str]) -> SkeletonMap:
    """The SkeletonMap to use for a file with joints ``names``; checks every mapped joint exists."""
    m = skeleton_spec(spec)
    if m == "auto":
        return detect(path, names)
    missing = [f"{s} -> {b}" for s, b in m.joints.items() if b not in names]
    if missing:
        raise BvhError(f"{path}: skeleton map {m.name!r} ({m.origin}) names joints the file lacks: "
                       f"{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}")
    return m
