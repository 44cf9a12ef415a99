"""The exploring agent (world-agnostic; sees only observations, never ground truth).

- :mod:`~recorders.agent.mapping` — 2D occupancy map from depth (floor / obstacle / seen cells),
  saved as ``explore_map.npz``.
- :mod:`~recorders.agent.planner` — obstacle inflation, fast-marching travel times (scikit-fmm),
  frontiers.
- :mod:`~recorders.agent.navigation` — the discrete-action step toward goal cells, and
  :class:`Navigator` (``go_to``, ``go_to_view``, ``look_at``, ``pixel_of``) for execution.
- :mod:`~recorders.agent.explorer` — the frontier exploration policy used in both stages.
"""

from recorders.agent.explorer import Explorer, ExplorerConfig, ExploreResult, explore
from recorders.agent.mapping import (
    AgentPose,
    MapConfig,
    OccupancyMap,
    backproject_depth,
    estimate_floor_z,
    pose_from_T,
)
from recorders.agent.navigation import NavConfig, Navigator, nav_action, project_point

MAP_FILENAME = "explore_map.npz"

__all__ = [
    "MAP_FILENAME",
    "AgentPose",
    "ExploreResult",
    "Explorer",
    "ExplorerConfig",
    "MapConfig",
    "NavConfig",
    "Navigator",
    "OccupancyMap",
    "backproject_depth",
    "estimate_floor_z",
    "explore",
    "nav_action",
    "pose_from_T",
    "project_point",
]
