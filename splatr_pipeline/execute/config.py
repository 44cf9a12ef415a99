"""Execution settings (one frozen dataclass, saved with every result)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ExecuteConfig:
    """How the agent replays matches. Distances in metres, angles in degrees."""

    #: only matches at or above this similarity are replayed (the match stage already filters)
    min_similarity: float = 0.0
    #: keep a viewpoint only if the target is within this camera distance (world reach is 1.5 m)
    view_max_dist_m: float = 1.3
    view_min_dist_m: float = 0.35
    #: how many viewpoints to try per target before giving up
    max_views: int = 4
    #: a retry view stands at least this far from every spot already tried
    retry_sep_m: float = 0.5
    #: pixels tried per view (nearby pixels on the object's surface) before moving on
    max_pixels_per_view: int = 3
    #: a pixel is "on the object" when its observed 3D point is this close to the perceived centre
    object_radius_m: float = 0.12
    #: the same for openable parts (drawer fronts, doors are larger)
    openable_radius_m: float = 0.3
    #: matches with a node higher than this above the camera are skipped (ceiling artefacts)
    max_above_camera_m: float = 0.4
    #: steps one walk to a view may take
    max_nav_steps: int = 80
    #: horizons the agent may use (positive looks down), in steps of the world's look angle
    horizons_deg: tuple[float, ...] = (-30.0, 0.0, 30.0, 60.0)
    #: place: distance from the goal point at which to stand
    place_max_dist_m: float = 1.2
    #: how far an openable's part travels from closed to fully open (drawer slide), m; used to
    #: turn the perceived displacement of an "open" match into a goal openness
    open_travel_m: float = 0.4
    #: record execution frames in the action log (MCAP + Zarr) every this many steps (1 = all)
    record_every: int = 1
