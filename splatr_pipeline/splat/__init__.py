"""Goal splat: point cloud, Gaussian splat training, goal-view rendering, 3DGS PLY export.

Modules: ``rasterize`` (differentiable rasterizer, torch and gsplat backends), ``ply`` (standard
3DGS PLY), ``scene`` (Gaussian parameters + initialisation), ``train`` (trainer and presets),
``stages`` (the ``pointcloud``, ``splat`` and ``render`` offline stages), ``goal_views`` (reader of
the render stage's output). Importing this package imports no torch.
"""
