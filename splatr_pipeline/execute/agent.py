"""The rearranging agent: replays matches in a live world through the World protocol only.

For each match it walks (``recorders.agent.Navigator`` on the saved exploration map, which it
keeps updating and which replans around refused moves) to a view of the object's perceived centre,
picks at a pixel whose observed surface lies on the object, walks to where the goal node is and
drops with snap (or puts at the goal point); openness changes open/close the object. Failures are
handled like a careful agent would: other pixels on the object, then other viewpoints, a bounded
number of times; a leftover held object is put down before the next pick; the step budget stops
everything.

Nothing here reads ground truth: ``world.held_object`` is used only as "is the hand empty" (the
challenge's agents know that too); its name is logged for the failure analysis only.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from recorders.agent.navigation import Navigator
from splatr_data.types import Action, ActionKind, Observation, StepResult
from splatr_pipeline.execute.config import ExecuteConfig
from splatr_pipeline.execute.geometry import candidate_pixels, in_view, project, spread_pixels

log = logging.getLogger(__name__)


class BudgetExhausted(Exception):
    """The unshuffle step budget is used up."""


@dataclass
class StepRecord:
    """One executed action, for the action log and the report's timeline."""

    step: int
    match_id: int | None
    phase: str
    action: Action
    success: bool
    message: str


#: outcome statuses of a match
STATUSES = (
    "placed",
    "opened",
    "not_seen",
    "pick_failed",
    "place_failed",
    "open_failed",
    "already_goal",
    "not_openable",
    "restored",
    "budget",
    "skipped",
)


@dataclass
class MatchOutcome:
    """What happened to one match; ``status`` is one of :data:`STATUSES`."""

    match_id: int
    kind: str
    status: str
    picked: bool = False
    placed: bool = False
    place_mode: str | None = None
    #: what the hand held after the pick (simulator name; for the failure analysis only)
    held_name: str | None = None
    views_tried: int = 0
    pixels_tried: int = 0
    steps: int = 0
    message: str = ""


@dataclass
class Rearranger:
    """Replays matches with a :class:`Navigator` (which owns the world, the map and the budget).

    ``on_step(obs, action, result, step, match_id, phase)`` sees every executed step.
    """

    nav: Navigator
    config: ExecuteConfig = field(default_factory=ExecuteConfig)
    on_step: Callable[[Observation, Action, StepResult, int, int | None, str], None] | None = None
    records: list[StepRecord] = field(default_factory=list)
    _match_id: int | None = None
    _phase: str = ""

    def __post_init__(self) -> None:
        inner = self.nav.on_step

        def hook(obs: Observation, action: Action, result: StepResult) -> None:
            if inner is not None:
                inner(obs, action, result)
            step = self.nav.steps_taken
            self.records.append(
                StepRecord(
                    step, self._match_id, self._phase, action, result.success, result.message
                )
            )
            if self.on_step is not None:
                self.on_step(obs, action, result, step, self._match_id, self._phase)

        self.nav.on_step = hook

    # ---- basics -----------------------------------------------------------------------------

    @property
    def world(self):
        return self.nav.world

    @property
    def obs(self) -> Observation:
        return self.nav.observation

    @property
    def steps(self) -> int:
        return self.nav.steps_taken

    def _check_budget(self) -> None:
        left = self.nav.steps_left
        if left is not None and left <= 0:
            raise BudgetExhausted

    def act(self, action: Action) -> StepResult:
        """One step of the world, counted against the budget and logged."""
        self._check_budget()
        return self.nav.step(action)

    def _pixel_action(self, kind: ActionKind, uv: tuple[float, float], **kw) -> StepResult:
        return self.act(Action(kind, x=float(uv[0]), y=float(uv[1]), **kw))

    def _reach(self) -> float:
        return min(self.config.view_max_dist_m, self.world.settings.reach_m)

    def pixels_on(
        self, target: np.ndarray, radius_m: float | None = None
    ) -> list[tuple[float, float]]:
        """Pixels of the current view whose observed surface is on the target (within reach)."""
        return candidate_pixels(
            self.obs.depth_m,
            self.obs.T_world_cam,
            self.obs.intrinsics,
            target,
            radius_m=radius_m or self.config.object_radius_m,
            max_range_m=self.world.settings.reach_m,
            limit=self.config.max_pixels_per_view,
        )

    def pixels_on_points(self, points: np.ndarray) -> list[tuple[float, float]]:
        """Pixels of the current view whose observed surface lies on the perceived object (within
        ``pick_tol_m`` of one of its node's points, within reach), the most central first."""
        from scipy.spatial import cKDTree

        from splatr_pipeline.execute.geometry import backproject

        obs = self.obs
        pts = backproject(obs.depth_m, obs.T_world_cam, obs.intrinsics)
        ok = np.isfinite(pts).all(-1)
        cam = np.asarray(obs.T_world_cam)[:3, 3]
        ok &= np.linalg.norm(np.nan_to_num(pts) - cam, axis=-1) <= self.world.settings.reach_m
        if not ok.any():
            return []
        ys, xs = np.nonzero(ok)
        d, _ = cKDTree(points).query(pts[ys, xs], k=1, distance_upper_bound=self.config.pick_tol_m)
        on = np.isfinite(d)
        if not on.any():
            return []
        ys, xs = ys[on], xs[on]
        h, w = obs.depth_m.shape
        order = np.argsort((ys - np.median(ys)) ** 2 + (xs - np.median(xs)) ** 2, kind="stable")
        return spread_pixels(
            (((xs[i] + 0.5) / w, (ys[i] + 0.5) / h) for i in order),
            limit=self.config.max_pixels_per_view,
        )

    def views(
        self,
        target: np.ndarray,
        radius_m: float | None = None,
        max_views: int | None = None,
        points: np.ndarray | None = None,
    ):
        """Generator of successive views of ``target``; each yields the pixels on it seen from
        there (possibly empty). The first view is the navigator's best spot; each retry stands
        somewhere else (at least ``retry_sep_m`` from every spot tried) and faces the target."""
        # the surface acted on is nearer than the centre: stand up to half the radius farther
        r = radius_m or self.config.object_radius_m
        reach = min(self.config.view_max_dist_m + 0.5 * r, self.world.settings.reach_m - 0.02)
        tried: list[np.ndarray] = []
        for k in range(self.config.max_views if max_views is None else max_views):
            self._check_budget()
            if k == 0:
                self.nav.go_to_view(
                    target, max_steps=self.config.max_nav_steps, reach_m=reach, attempts=2
                )
            else:
                spot = self._other_spot(target, reach, tried)
                if spot is None:
                    return
                self.nav.go_to(spot, max_steps=self.config.max_nav_steps)
                self._check_budget()
                self.nav.look_at(target)
            self._check_budget()
            tried.append(self.nav.pose.xy.copy())
            on = self.pixels_on_points(points) if points is not None and len(points) else []
            yield on + [p for p in self.pixels_on(target, radius_m) if p not in on]

    def _other_spot(
        self, target: np.ndarray, reach: float, tried: list[np.ndarray]
    ) -> np.ndarray | None:
        """The nearest view spot of ``target`` away from the spots already tried."""
        m = self.nav.map
        spots = self.nav.view_spots(target, reach_m=reach, min_dist_m=self.config.view_min_dist_m)
        cells = np.argwhere(spots)
        if cells.size == 0:
            return None
        xy = m.cell_to_world(cells)
        far = np.ones(len(xy), bool)
        for t in tried:
            far &= np.linalg.norm(xy - t[None], axis=1) >= self.config.retry_sep_m
        if not far.any():
            return None
        xy = xy[far]
        here = self.nav.pose.xy
        return xy[int(np.argmin(np.linalg.norm(xy - here[None], axis=1)))]

    # ---- the match loop ---------------------------------------------------------------------

    def run_match(self, match: dict) -> MatchOutcome:
        """Replay one match (a row of ``matches.parquet`` as a dict)."""
        mid = int(match["match_id"])
        kind = str(match.get("kind", "move"))
        self._match_id = mid
        start = self.steps
        out = MatchOutcome(mid, kind, status="skipped")
        cam_z = float(self.nav.pose.z)
        top = max(float(match["current_centroid"][2]), float(match["goal_centroid"][2]))
        if top > cam_z + self.config.max_above_camera_m:
            # nothing is picked from or put on the ceiling: a node up there is a render artefact
            out.message = f"node {top:.2f} m high, above the agent's reach; skipped"
            self._match_id = None
            return out
        try:
            if kind in ("open", "probe") and self.config.probes and _has_evidence(match):
                self._probe(match, out)
            elif kind == "open":
                self._open(match, out)
            elif kind == "probe":
                out.message = "probes are off"
            else:
                self._move(match, out)
        except BudgetExhausted:
            if out.status == "skipped":
                out.status = "budget"
            out.message = "step budget exhausted"
        out.steps = self.steps - start
        self._match_id = None
        self._phase = ""
        return out

    def _move(self, match: dict, out: MatchOutcome) -> None:
        if self.world.held_object is not None:  # a previous place failed: put it down first
            self._phase = "drop-leftover"
            self.act(Action(ActionKind.DROP))
        src = np.asarray(match["current_centroid"], dtype=np.float64)
        dst = np.asarray(match["goal_centroid"], dtype=np.float64)
        self._phase = "pick"
        seen = False
        node_pts = _points(match.get("current_points")) if self.config.pick_on_points else None
        refused = 0
        for pixels in self.views(src, points=node_pts):
            out.views_tried += 1
            seen |= bool(pixels)
            for uv in pixels:
                out.pixels_tried += 1
                res = self._pixel_action(ActionKind.PICKUP, uv)
                if res.success and self.world.held_object is not None:
                    out.picked = True
                    break
                out.message = res.message
            if out.picked:
                break
            # the world refused every pixel of the object from this many views: it is not
            # something to pick up (a drawer front, a shelf); a probe may still handle it
            refused += bool(pixels)
            if refused >= self.config.max_refused_pick_views:
                break
        if not out.picked:
            out.status = "pick_failed" if seen else "not_seen"
            if not seen:
                out.message = "object not seen from any view"
            return
        out.held_name = self.world.held_object
        out.status = "place_failed"  # until placed (also if the budget ends mid-way)
        self._phase = "place"
        self._place(dst, out)

    def _place(self, dst: np.ndarray, out: MatchOutcome) -> None:
        """Stand where the goal point is in reach and in view (other spots on retries) and drop
        with snap there. Where no view meets the snap's preconditions or the drop fails, put the
        object on the surface at the goal point; if nothing works, put it down to free the hand."""
        reach = self.world.settings.reach_m - 0.02
        for _pixels in self.views(dst):
            out.views_tried += 1
            cam = np.asarray(self.obs.T_world_cam)[:3, 3]
            if float(np.linalg.norm(dst - cam)) <= reach and self.nav.in_view(dst):
                res = self.act(Action(ActionKind.DROP))
                if res.success and self.world.held_object is None:
                    out.placed, out.place_mode, out.status = True, "snap", "placed"
                    return
                out.message = res.message
                break
        uv, _ = project(dst[None], self.obs.T_world_cam, self.obs.intrinsics)
        tries = [(float(np.clip(uv[0, 0], 0, 1)), float(np.clip(uv[0, 1], 0, 1)), dst)]
        tries += [(u, v, None) for u, v in self.pixels_on(dst)]
        for u, v, point in tries:
            res = self._pixel_action(
                ActionKind.PUT,
                (u, v),
                **({"point_world": tuple(float(c) for c in point)} if point is not None else {}),
            )
            if res.success and self.world.held_object is None:
                out.placed, out.place_mode, out.status = True, "put", "placed"
                return
            out.message = res.message
        res = self.act(Action(ActionKind.DROP))  # free the hand for the next match
        out.place_mode = "dropped" if res.success else None

    def goal_openness(self, match: dict) -> float:
        """Estimate the openness to set from the node pair (perception only).

        A drawer or door opens toward the side it is seen from, so the sign of the goal node's
        displacement from the current node along the direction to the camera says which way to
        go: goal farther out means open by (distance / ``open_travel_m``), goal farther in means
        close (openness 0, the usual goal state). A match may carry ``goal_openness``.
        """
        given = match.get("goal_openness")
        if given is not None and not (isinstance(given, float) and math.isnan(given)):
            return float(np.clip(given, 0.0, 1.0))
        cur = np.asarray(match["current_centroid"], dtype=np.float64)
        goal = np.asarray(match["goal_centroid"], dtype=np.float64)
        cam = np.asarray(self.obs.T_world_cam)[:3, 3]
        out_dir = cam[:2] - cur[:2]
        n = float(np.linalg.norm(out_dir))
        if n < 1e-6:
            return 0.0
        delta = goal[:2] - cur[:2]
        if float(np.dot(delta, out_dir / n)) <= 0.0:
            return 0.0
        # the two centroids lie on the slide axis: their distance is the travel between states
        # (the current state is taken as closed, the common case when the goal is more open)
        return float(np.clip(np.linalg.norm(delta) / self.config.open_travel_m, 0.0, 1.0))

    def _open(self, match: dict, out: MatchOutcome) -> None:
        target = np.asarray(match["current_centroid"], dtype=np.float64)
        self._phase = "open"
        seen = False
        for pixels in self.views(target, self.config.openable_radius_m):
            out.views_tried += 1
            seen |= bool(pixels)
            openness = self.goal_openness(match)
            for uv in pixels:
                out.pixels_tried += 1
                res = self._pixel_action(ActionKind.OPEN, uv, openness=openness)
                if res.success:
                    out.status = "opened"
                    return
                out.message = res.message
        out.status = "open_failed" if seen else "not_seen"

    # ---- openness probes --------------------------------------------------------------------

    def _agreement(self, pts: np.ndarray) -> tuple[float, int]:
        """How well the current view agrees that a surface is at the world points: each point
        projecting into the view with a depth is *confirmed* (the view's surface is at its depth
        ± ``probe_tol``), *seen through* (the view sees beyond it: nothing there) or hidden
        (something nearer; undecided). Returns ((confirmed + 1) / (confirmed + seen through +
        2), decided points)."""
        if len(pts) == 0:
            return 0.5, 0
        obs = self.obs
        uv, z = project(pts, obs.T_world_cam, obs.intrinsics)
        ok = in_view(uv, z, margin=0.0)
        if not ok.any():
            return 0.5, 0
        d = obs.depth_m
        h, w = d.shape
        u = np.clip((uv[ok, 0] * w).astype(int), 0, w - 1)
        v = np.clip((uv[ok, 1] * h).astype(int), 0, h - 1)
        dz, zz = d[v, u], z[ok]
        valid = dz > 0
        tol = self.config.probe_tol_m + self.config.probe_tol_rel * zz
        conf = int((valid & (np.abs(dz - zz) < tol)).sum())
        through = int((valid & (dz > zz + tol)).sum())
        return (conf + 1) / (conf + through + 2), conf + through

    def _judge(self, goal_pts: np.ndarray, cur_pts: np.ndarray) -> tuple[float, float, int]:
        """(agreement with the goal surface, agreement with the current surface, points)."""
        ag, ng = self._agreement(goal_pts)
        ac, nc = self._agreement(cur_pts)
        return ag, ac, ng + nc

    def _probe_pixels(
        self, cur_pts: np.ndarray, target: np.ndarray, near: list[tuple[float, float]]
    ) -> list[tuple[float, float]]:
        """Pixels to act on: where the current surface is visible now (its points that the
        view agrees with), nearest its image centre first; then pixels near the target."""
        out: list[tuple[float, float]] = []
        obs = self.obs
        if len(cur_pts):
            uv, z = project(cur_pts, obs.T_world_cam, obs.intrinsics)
            ok = in_view(uv, z)
            d = obs.depth_m
            h, w = d.shape
            u = np.clip((uv[:, 0] * w).astype(int), 0, w - 1)
            v = np.clip((uv[:, 1] * h).astype(int), 0, h - 1)
            tol = self.config.probe_tol_m + self.config.probe_tol_rel * np.abs(z)
            ok &= (d[v, u] > 0) & (np.abs(d[v, u] - z) < tol)
            if ok.any():
                c = uv[ok].mean(0)
                by_centre = uv[ok][np.argsort(np.linalg.norm(uv[ok] - c, axis=1))]
                out = spread_pixels(map(tuple, by_centre), limit=self.config.probe_pixels)
        return out + [p for p in near if p not in out]

    def _open_in_box(
        self,
        ev: np.ndarray,
        openness: float,
        fallback: tuple[float, float],
        *,
        stay: bool = False,
    ) -> tuple[StepResult, tuple[float, float]]:
        """Open the part to ``openness`` where it is now: a pixel whose observed surface lies in
        the height band of ``ev`` (± ``probe_box_margin_m``; the part's moved surface or the
        evidence) within ``probe_box_travel_m`` horizontally of its bounds (a drawer or door
        moves sideways, not up or down). First ``fallback`` (the pixel that worked last) where
        ``probe_same_pixel`` and its surface is in the band (or ``stay``: the last action there
        moved nothing, so the part it set is still under it), then the band's pixels nearest
        its middle (a few; refusals change nothing), then ``fallback`` regardless."""
        from splatr_pipeline.execute.geometry import backproject

        cfg = self.config
        obs = self.obs
        lo, hi = ev.min(0), ev.max(0)
        m, t = cfg.probe_box_margin_m, cfg.probe_box_travel_m
        lo = lo - np.array([t, t, m])
        hi = hi + np.array([t, t, m])
        pts = backproject(obs.depth_m, obs.T_world_cam, obs.intrinsics)
        inside = np.all((pts >= lo) & (pts <= hi), axis=-1)
        cam = np.asarray(obs.T_world_cam)[:3, 3]
        inside &= np.linalg.norm(pts - cam, axis=-1) <= self.world.settings.reach_m
        if inside.sum() < 3:
            return self._pixel_action(ActionKind.OPEN, fallback, openness=openness), fallback
        h, w = obs.depth_m.shape
        tried: list[tuple[float, float]] = []
        if self.config.probe_same_pixel:
            # the pixel that moved the part last, while its surface is still in the band
            px = min(int(fallback[0] * w), w - 1), min(int(fallback[1] * h), h - 1)
            if stay or inside[px[1], px[0]]:
                tried.append(fallback)
                res = self._pixel_action(ActionKind.OPEN, fallback, openness=openness)
                if res.success:
                    return res, fallback
        ys, xs = np.nonzero(inside)
        p = pts[ys, xs]
        mid = 0.5 * (ev.min(0) + ev.max(0))
        rank = np.abs(p[:, 2] - mid[2]) + 0.25 * np.linalg.norm(p[:, :2] - mid[None, :2], axis=1)
        for k in np.argsort(rank):
            uv = ((xs[k] + 0.5) / w, (ys[k] + 0.5) / h)
            if any(abs(uv[0] - a) + abs(uv[1] - b) < 0.05 for a, b in tried):
                continue
            tried.append(uv)
            res = self._pixel_action(ActionKind.OPEN, uv, openness=openness)
            if res.success:
                return res, uv
            if len(tried) >= cfg.probe_pixels:
                break
        # last: the pixel that worked before
        return self._pixel_action(ActionKind.OPEN, fallback, openness=openness), fallback

    def _moved_surface(
        self, depth_before: np.ndarray, fallback: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """World points of the surface that moved since ``depth_before`` (the agent stands
        still during a sweep, so only the operated part changes the view): at each pixel whose
        depth changed by more than ``probe_tol_m``, the nearer of the two surfaces; and whether
        anything moved. Where fewer than ``probe_moved_min_px`` pixels changed, ``fallback``
        (also where tracking is off)."""
        from splatr_pipeline.execute.geometry import backproject

        cfg = self.config
        d0, d1 = depth_before, self.obs.depth_m
        changed = (d0 > 0) & (d1 > 0) & (np.abs(d1 - d0) > cfg.probe_tol_m)
        moved = int(changed.sum()) >= cfg.probe_moved_min_px
        if not (moved and cfg.probe_track_moved):
            return fallback, moved
        near = np.where(changed, np.minimum(d0, d1), 0.0)
        return backproject(near, self.obs.T_world_cam, self.obs.intrinsics)[changed], moved

    def _setting_score(
        self, goal_pts: np.ndarray, cur_pts: np.ndarray, depth0: np.ndarray
    ) -> tuple[float, float, float, float]:
        """(score = goal - current agreement, goal agreement, current agreement, share of the
        view's pixels whose depth changed since the untouched view) of the current view."""
        ag, ac, _ = self._judge(goal_pts, cur_pts)
        d = self.obs.depth_m
        # the agent stands still during a sweep: only the part changes the view, so the share
        # of pixels whose depth changed says how far the part is from its untouched state
        ok = (d > 0) & (depth0 > 0)
        changed = np.abs(d - depth0) > self.config.probe_tol_m
        diff = float(changed[ok].mean()) if ok.any() else 0.0
        return ag - ac, ag, ac, diff

    def _probe(self, match: dict, out: MatchOutcome) -> None:
        """Find the openness whose view agrees with the goal surface (perception only).

        At a view of the node: if it already looks like the goal, do nothing. Otherwise open
        the thing under a pixel of the current surface to each of ``probe_openness`` in turn
        (stopping once one looks like the goal) and keep the best; where none beats the
        untouched state clearly, set back the value that looks most like the untouched state
        (within the grid's half step of it, inside the challenge's 0.2 tolerance). Non-openable
        things refuse the first action and are left alone.
        """
        cfg = self.config
        goal_pts = _points(match.get("goal_points"))
        cur_pts = _points(match.get("current_points"))
        target = 0.5 * (
            np.asarray(match["current_centroid"], np.float64)
            + np.asarray(match["goal_centroid"], np.float64)
        )
        self._phase = "probe"
        judged = False
        for near in self.views(target, cfg.openable_radius_m, max_views=cfg.probe_views):
            out.views_tried += 1
            ag0, ac0, n = self._judge(goal_pts, cur_pts)
            if n < cfg.probe_min_points:
                continue
            judged = True
            if ag0 >= cfg.probe_done_goal and ac0 <= cfg.probe_done_current:
                out.status, out.message = "already_goal", f"looks like the goal ({ag0:.2f})"
                return
            depth0 = self.obs.depth_m.copy()
            pixel, msgs = None, []
            first = cfg.probe_openness[0]
            for uv in self._probe_pixels(cur_pts, target, near)[: cfg.probe_pixels]:
                out.pixels_tried += 1
                res = self._pixel_action(ActionKind.OPEN, uv, openness=first)
                if res.success:
                    pixel = uv
                    break
                msgs.append(res.message)
            if pixel is None:
                out.message = msgs[-1] if msgs else "no pixel on it"
                if msgs and all("beyond reach" in m for m in msgs):
                    continue
                out.status = "not_openable"
                return
            tried = {first: self._setting_score(goal_pts, cur_pts, depth0)}
            last = first
            # the part to keep acting on: the evidence, until an action shows which surface moves
            part, moved = self._moved_surface(depth0, np.concatenate([goal_pts, cur_pts]))

            def sweep_to(c: float, tried: dict = tried, depth0: np.ndarray = depth0) -> bool:
                """Set the part to ``c`` and score the view; False where the world refused."""
                nonlocal part, moved, pixel, last
                before = self.obs.depth_m.copy()
                res, pixel = self._open_in_box(part, c, fallback=pixel, stay=not moved)
                if not res.success:
                    out.message = res.message
                    return False
                part, moved = self._moved_surface(before, part)
                last = c
                tried[c] = self._setting_score(goal_pts, cur_pts, depth0)
                return True

            for c in cfg.probe_openness[1:]:
                _, ag, ac, _ = tried[last]
                if ag >= cfg.probe_done_goal and ac <= cfg.probe_done_current:
                    break
                if not sweep_to(c):
                    break
            top = max(v[0] for v in tried.values())
            best = min(c for c in tried if tried[c][0] >= top - cfg.probe_plateau_eps)
            gain = tried[best][0] - (ag0 - ac0)
            if gain >= cfg.probe_margin and (
                tried[best][1] >= cfg.probe_min_goal
                or (tried[best][0] >= cfg.probe_min_score and gain >= cfg.probe_strong_margin)
            ):
                final, status = best, "opened"
            else:
                # back to the setting that looks most like the untouched view: fewest changed
                # pixels, and a score like the untouched one (the grid is coarser than the
                # challenge's tolerance, a neighbour of the untouched setting is not good enough).
                # A sweep that stopped early (a setting looked like the goal, not clearly better
                # than the untouched state) first tries the rest: the untouched one may be there
                if cfg.probe_restore_sweep:
                    for c in cfg.probe_openness:
                        if min(v[3] for v in tried.values()) <= cfg.probe_unchanged_frac:
                            break
                        if c not in tried and not sweep_to(c):
                            break
                final = min(tried, key=lambda c: tried[c][3] + abs(tried[c][0] - (ag0 - ac0)))
                status = "restored"
            out.message = (
                f"untouched {ag0 - ac0:+.2f}; "
                + ", ".join(f"{c:.2f}:{v[0]:+.2f}" for c, v in tried.items())
                + f" -> {final:.2f}"
            )
            if final != last:
                res, _ = self._open_in_box(part, final, fallback=pixel, stay=not moved)
                if not res.success:
                    out.status = "open_failed"
                    return
            out.status = status
            return
        out.status = "open_failed" if judged else "not_seen"


def _points(v) -> np.ndarray:
    if v is None:
        return np.zeros((0, 3))
    return np.asarray(list(v), np.float64).reshape(-1, 3)


def _has_evidence(match: dict) -> bool:
    return len(_points(match.get("goal_points"))) + len(_points(match.get("current_points"))) > 0
