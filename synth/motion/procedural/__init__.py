"""Procedural motion: parametric primitives with randomised timing, amplitude and style.

The built-in default source, so a dataset can be generated with nothing downloaded.
See ``synth.motion.procedural.source.ProceduralSource`` and docs/synth.md for its limits.
"""
from .source import ProceduralSource

__all__ = ["ProceduralSource"]
