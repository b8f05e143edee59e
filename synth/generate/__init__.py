"""The generate job (``xformer generate``): ``run`` (orchestration: plan, resume, pool, manifest),
``plan`` (which frame each sample takes, which shards each array job writes), ``resume``
(what a rerun keeps), ``pool`` (the worker processes and the progress bar), ``worker``
(one shard), ``render_check`` (render options checked up front), ``errors``.
"""
