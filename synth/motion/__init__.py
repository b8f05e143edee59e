"""Motion sources: what the generator poses bodies with, as SMPL parameters in a y-up world.

``source`` (the interface every source implements, and the subsampling by time),
``build`` (the source a config names), and the sources: ``procedural`` (synthetic
motion from primitives), ``motion_file`` / ``motion_file_source`` (motion-set files,
the shipped CMU set, ``pose_variety`` copies), ``bvh`` (BVH files retargeted to SMPL),
``amass`` (AMASS releases, read through ``npz_rows``).
"""
