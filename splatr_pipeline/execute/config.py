"""Execution settings (one frozen dataclass, saved with every result)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from splatr_pipeline.overrides import apply_overrides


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
    #: the part is searched as the surface in a height band (± margin) within
    #: ``probe_box_travel_m`` horizontally: the band of the surface the sweep's last action
    #: moved, before any action the evidence's
    probe_box_margin_m: float = 0.03
    probe_box_travel_m: float = 0.3
    #: every step of a sweep acts first at the pixel that moved the part last (the same part:
    #: a dresser's drawers lie a few centimetres apart) while its surface is in the part's
    #: height band; the band's middle only where that pixel left the band or is refused
    probe_same_pixel: bool = True
    #: of the settings scoring within this of the best, keep the least open: a part opened
    #: beyond its goal hides the goal surface rather than contradicting it, so scores plateau
    #: above the goal setting (0 keeps the best score)
    probe_plateau_eps: float = 0.05
    #: the sweep follows the surface its last action moved (the pixels whose depth changed by
    #: more than ``probe_tol_m``, at least this many) instead of the evidence's height band,
    #: which can span two drawers
    probe_track_moved: bool = True
    probe_moved_min_px: int = 20
    #: before putting a part back to the setting most like its untouched view, try the
    #: settings the sweep skipped (it stops at the first that looks like the goal) until one
    #: changes at most ``probe_unchanged_frac`` of the view's pixels
    probe_restore_sweep: bool = True
    probe_unchanged_frac: float = 0.002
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


def execute_config(overrides: dict[str, Any] | None = None) -> ExecuteConfig:
    """The defaults with ``--set execute.FIELD=VALUE`` overrides applied (lists become tuples);
    an unknown field is a :class:`~splatr_data.errors.ConfigError`."""
    return apply_overrides(ExecuteConfig(), overrides, "execute")


def split_overrides(
    overrides: dict[str, dict[str, Any]],
) -> tuple[dict[str, dict[str, Any]], ExecuteConfig]:
    """``--set`` overrides of a command that processes and executes: the offline stages' (every
    key but "execute") and the executor's config."""
    stages = {k: v for k, v in overrides.items() if k != "execute"}
    return stages, execute_config(overrides.get("execute"))
