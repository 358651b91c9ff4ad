"""Scale-out: a long capture cut into segments at key frames, each coded on its own (on a Dask
cluster or one after another) and joined into one stream (docs/scale-out.md).

Dask is imported by `cluster` only, and only when a run asks for workers or a scheduler; the
decoder never imports this package.
"""
