"""synth: motion capture (AMASS or procedural) -> augmented keypoint samples -> HDF5 shards.

Modules: ``config`` (typed settings, paper defaults), ``motion`` (the source interface),
``amass`` and ``procedural`` (sources), ``recipe`` and ``geometry`` (pure math of a
sample), ``pipeline`` (one chunk of samples), ``plan`` (what goes where), ``shards``
(format, writer, ``ShardDataset`` reader), ``manifest``, ``runner`` (the generate job),
``verify``. Importing ``synth`` imports nothing heavy (no h5py, no torch).
"""
__version__ = "0.1.0"
