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
    #: stop picking after this many views where every pixel tried was refused
    max_refused_pick_views: int = 2
    #: a retry view stands at least this far from every spot already tried
    retry_sep_m: float = 0.5
    #: pixels tried per view (nearby pixels on the object's surface) before moving on
    max_pixels_per_view: int = 3
    #: a pixel is "on the object" when its observed 3D point is this close to the perceived centre
    object_radius_m: float = 0.12
    #: pick at pixels whose surface is on the current node's points (within ``pick_tol_m``)
    #: where the match carries them, before the pixels near the centre
    pick_on_points: bool = True
    pick_tol_m: float = 0.03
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
    # ---- openness probes ("open" pairs with evidence and "probe" rows of the match stage) ----
    #: try probes at all (after every move)
    probes: bool = True
    #: at most this many probes per episode (highest priority first)
    max_probes: int = 24
    #: viewpoints tried per probe
    probe_views: int = 2
    #: openness values tried, in order (the goal state is most often closed)
    #: (after the first, monotonic: the part slides steadily and stays trackable)
    probe_openness: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    #: the part is tracked as the surface in its evidence's height band (± margin) within
    #: ``probe_box_travel_m`` horizontally of the evidence
    probe_box_margin_m: float = 0.03
    probe_box_travel_m: float = 0.3
    #: a point agrees with the view when |observed depth - its depth| < abs + rel * depth
    probe_tol_m: float = 0.04
    probe_tol_rel: float = 0.01
    #: projected evidence points needed to judge a view
    probe_min_points: int = 30
    #: the view already looks like the goal (nothing to do) / a setting is good enough to stop
    #: the sweep: goal surface agreement at least this and current surface agreement at most
    #: ``probe_done_current``
    probe_done_goal: float = 0.7
    probe_done_current: float = 0.3
    #: keep the best setting only if its score (goal agreement - current agreement) beats the
    #: untouched state's by ``probe_margin`` and it agrees with the goal surface at least
    #: ``probe_min_goal``, or it beats it by ``probe_strong_margin`` and scores at least
    #: ``probe_min_score``; otherwise put the object back to the setting that looks most like
    #: the untouched state
    probe_margin: float = 0.25
    probe_min_goal: float = 0.5
    probe_min_score: float = 0.0
    probe_strong_margin: float = 0.75
    #: pixels tried per view to find something that opens
    probe_pixels: int = 3
