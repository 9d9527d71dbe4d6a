"""Private numba kernels, grouped by concept, each behind a public wrapper in :mod:`canon`.

- :mod:`canon._kernels.softmap` — streamed soft maps S(A, B) @ F and their gradients
  (wrapper: :func:`canon.losses.softmap.softmap_apply`).
- :mod:`canon._kernels.neighbors` — exact nearest neighbours by blocked brute force
  (wrapper: :func:`canon.matching.neighbors.nearest_neighbors`).
- :mod:`canon._kernels.maxpool` — the arg-max over the points of per-point features, for
  the max-pool's backward (wrapper: :func:`canon.nets.pointnet.max_pool`).

Kernels take contiguous arrays of one float dtype and write into preallocated outputs; they
do not validate. Flags live in :mod:`canon._kernels._config`; :mod:`._intrinsics` holds the
LLVM intrinsics that make the row loops vectorise, and :mod:`._blas` keeps scipy's BLAS
single-threaded while numba's threads call it (one BLAS product per thread and block).
"""
