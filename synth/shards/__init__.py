"""Keypoint shards on disk: ``schema`` (what a shard holds), ``writer`` and ``reader``,
the codecs of their per-sample blobs (``masks``: bit-packed silhouettes, ``images``: JPEG
crops and keypoint visibility), the dataset's ``manifest`` (and ``xformer merge``), the
start-up ``check`` readers run and the full audit ``verify``.
"""
