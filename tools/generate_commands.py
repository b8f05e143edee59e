"""The ``xformer generate`` argv of the project's standard data sets: the demo's and the shipped
checkpoint's training sets (``training_command``) and the held-out sets (``tools.heldout_sets``),
run by the demo, ``xformer eval --heldout``, ``tools.build_default_checkpoint`` and the benchmarks.

Every setting beyond the body model, size, seed and output folder is a ``key.sub=value`` override of the
generation config (synth.config), so the argv reads as the config it makes.
"""
from typing import List, Sequence

#: the detector-like 2D errors (docs/synth.md, "Detector-like 2D errors")
DETECTOR_NOISE = ("noise.model=detector",)
#: the training sets' recipe: half the samples with those errors, half exact (a network that never
#: sees exact inputs does worse on them; docs/results.md, "The training recipe")
TRAINING_NOISE = DETECTOR_NOISE + ("noise.detector.clean_prob=0.5",)
#: pose variety of the shipped checkpoint's training set: mirrored clips, a perturbed copy, 2,000 random poses
POSE_VARIETY = ("source.pose_variety.mirror=true", "source.pose_variety.perturbed_copies=1",
                "source.pose_variety.random_poses=2000")
#: the procedural primitives of the procedural training set (the held-out set has the others)
TRAIN_PRIMITIVES = "walk,run,squat,reach,wave"


def generate_command(out, samples: int, seed: int, settings: Sequence[str] = (), workers: int = 2,
                     model: str = "open") -> List[str]:
    """``xformer generate`` argv of ``samples`` samples in ``out``: 2,048 samples a shard, quiet, then ``settings``
    (overrides, which a caller may extend with more)."""
    return ["generate", "--model", model, "--workers", str(workers), "--quiet", "--out", str(out),
            "--num-samples", str(samples), "--seed", str(seed), "samples_per_shard=2048", *settings]


def training_command(out, samples: int, source: str = "cmu", workers: int = 2, model: str = "open",
                     detector_noise: bool = True) -> List[str]:
    """The ``xformer generate`` argv of a training set in ``out``: the paper's recipe plus detector-like 2D
    errors on half the samples (``TRAINING_NOISE``); ``source`` cmu (the training subjects) or procedural."""
    src = ("source.kind=cmu", "source.split=train") if source == "cmu" else \
        (f"source.primitives={TRAIN_PRIMITIVES}", "source.procedural_seed=1")
    return generate_command(out, samples, 1, src + (TRAINING_NOISE if detector_noise else ()), workers, model)
