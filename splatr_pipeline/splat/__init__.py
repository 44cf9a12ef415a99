"""Goal splat: point cloud, Gaussian splat training, goal-view rendering, 3DGS PLY export.

Modules: ``rasterize`` (differentiable rasterizer shaped like gsplat's ``rasterization``; torch
and gsplat backends; a dense reference), ``rasterize_cpu`` (a forward-only numba CPU backend for
inference renders), ``ply`` (standard 3DGS PLY), ``pointcloud``
(back-projection + voxels), ``train`` (initialisation, trainer, presets, metrics), ``stages``
(the ``pointcloud``, ``splat`` and ``render`` offline stages), ``goal_views`` (reader/writer of
the render stage's output, torch-free), ``synthetic`` (a ray-cast room for tests and benches).
Importing this package imports no torch.
"""
