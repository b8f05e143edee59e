"""Rendering posed meshes into the crops (needs the 'render' extra; importing this package loads no GL).

``crops`` (silhouettes, depth, RGB and shaded renders through the crop camera),
``gl_context`` (the one offscreen GL context per process), ``appearance`` (skin, clothing
and background colours of the RGB renders).
"""
