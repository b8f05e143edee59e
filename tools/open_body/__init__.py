"""Builder of the open SMPL-compatible body model (``smpl_layer/data/open_body_*.npz``).

The model is derived from the ``anny`` package (Apache-2.0 code, CC0 MakeHuman
assets), using only what ships in its wheel. ``tools/build_open_body.py`` is the
entry point; the modules here are small, mostly pure helpers:

- ``skeleton``: SMPL joint names/parents, the anny bone -> SMPL joint recipe,
  the anny -> SMPL frame change (numpy only).
- ``geometry``: rotations, winding numbers, T-pose and body measurements
  (numpy only; the tests use it).
- ``fit``: PCA shape space, NNLS vertex regressors, weight aggregation (numpy/scipy).
- ``anny_source``: everything that touches anny/torch: models, T-pose, shape draws.
- ``recipe``: the build recipe (``Recipe``) and ``build_model``, used by the CLI and tests.
- ``export``: the SMPL-layout ``.npz`` writer and its metadata record.
- ``figure``: the matplotlib picture in docs/img.
"""
