"""Stitching whole-painting maps from per-tile maps (see docs/stitching.md).

Pure maths over arrays: ``registration``, ``global_solve``, ``harmonise``,
``blending``, ``resample``. The plan (``plan``) and the in-memory or
out-of-core assembly (``stitch``, ``canvas``) sit on top; the entry point is
``processing.stitching.stitch.stitch_folder``.

Nothing is imported here, so importing one submodule (say ``registration``)
does not load zarr, tifffile or dask.
"""
