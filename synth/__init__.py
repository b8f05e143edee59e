"""synth: motion capture (AMASS, motion sets, BVH or procedural) -> augmented keypoint samples -> HDF5 shards.

Modules: ``config`` (typed settings, paper defaults), ``bodies`` (the body models of a run),
``recipe``, ``geometry``, ``rng`` and ``detector_noise`` (pure math of a sample),
``samples`` (one chunk of samples), ``atomic_io`` (every file written atomically),
``folder_lock``, ``progress``. Packages: ``motion`` (the motion sources), ``generate``
(the generate job), ``shards`` (format, writer, reader, manifest, checks), ``render``
(silhouettes and RGB crops). Importing ``synth`` imports nothing heavy (no h5py, no torch).
"""
__version__ = "0.1.0"
