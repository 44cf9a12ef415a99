"""Build the HTML report of one executed episode from what the dataset holds.

Every section reads files only (recordings, stage outputs, results), so a report can be rebuilt
from a shared dataset without the world. Sections whose inputs are missing are left out with a
note. Ground truth appears only in the scoring sections (metrics, per-object energies, top views).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from splatr_data.dataset import Dataset, EpisodeStore
from splatr_data.errors import DataError
from splatr_pipeline.report import draw
from splatr_pipeline.report.html import Cards, Figure, ImageRow, Report, Table, Text

log = logging.getLogger(__name__)

REPORT_FILE = "report.html"


def _stage_dir(ep: EpisodeStore, stage: str) -> Path | None:
    from splatr_pipeline.stages import current_stage_dir

    try:
        return current_stage_dir(ep, stage)
    except DataError:
        return None


def _rows(ep: EpisodeStore, stage: str, file: str, drop: tuple[str, ...] = ()) -> list[dict] | None:
    import pyarrow.parquet as pq

    d = _stage_dir(ep, stage)
    if d is None or not (d / file).is_file():
        return None
    cols = [c for c in pq.read_schema(d / file).names if c not in drop]
    return pq.read_table(d / file, columns=cols).to_pylist()


def _png_mask(data: bytes | None) -> np.ndarray | None:
    if not data:
        return None
    from splatr_pipeline.perception.masks import png_to_mask

    return png_to_mask(data)


def _box_uv(bbox_px, w: int, h: int) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = (float(v) for v in bbox_px)
    return x0 / w, y0 / h, (x1 - 1) / w, (y1 - 1) / h


def _goal_views(ep: EpisodeStore):
    d = _stage_dir(ep, "render")
    if d is None:
        return None
    try:
        from splatr_pipeline.perception.goal_views import open_goal_views

        return open_goal_views(d)
    except (ImportError, DataError, OSError) as exc:
        first = exc
    try:
        from splatr_pipeline.splat.goal_views import GoalViews

        return GoalViews(d)
    except (ImportError, DataError, OSError) as exc:
        log.warning("goal renders unreadable: %s; %s", first, exc)
        return None


def _fmt(v: float | None, pct: bool = False) -> str:
    if v is None:
        return "–"
    return f"{100 * v:.1f} %" if pct else f"{v:.3f}"


def build_report(
    dataset: Dataset,
    episode_id: str,
    *,
    timings: dict[str, float] | None = None,
    title: str | None = None,
    n_walkthrough: int = 8,
    n_pairs: int = 6,
) -> Report:
    """The report of one episode (see module doc). ``timings``: stage -> seconds to show."""
    from splatr_pipeline.execute.results import has_result, read_result

    ep = dataset.require_episode(episode_id)
    spec = ep.spec
    result = read_result(ep.results_dir) if has_result(ep.results_dir) else None
    subtitle = f"world {spec.world} · room {spec.room} · split {spec.split}"
    if result is not None:
        subtitle += (
            f" · profile {result.profile} · budget {result.budget_name} "
            f"({result.budget_steps} unshuffle steps)"
        )
    subtitle += f" · built {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    rep = Report(title or f"splatr · {episode_id}", subtitle)

    # --- metrics ----------------------------------------------------------------------------
    if result is not None:
        rep.section(
            "Result (RoomR metrics)",
            Cards(
                [
                    ("%FixedStrict", _fmt(result.fixed_strict, True)),
                    ("Success", "yes" if result.success else "no"),
                    ("Misplaced (end/start)", _fmt(result.misplaced)),
                    ("Energy remaining", _fmt(result.energy_remaining)),
                    ("%Fixed", _fmt(result.fixed, True)),
                    ("objects changed", str(result.start_misplaced)),
                    ("newly misplaced", str(result.newly_misplaced)),
                    (
                        "steps (explore + execute)",
                        f"{result.exploration_steps} + {result.execution_steps} "
                        f"/ {result.budget_steps}",
                    ),
                ]
            ),
            Text(
                "Scored with ground-truth object states (goal = walkthrough, start = unshuffle "
                "start, end = after execution); nothing else in the pipeline reads them."
            ),
        )
    else:
        rep.section("Result", Text("This episode has not been executed yet (`splatr execute`)."))

    # --- top views --------------------------------------------------------------------------
    tops = [
        (name, ep.results_dir / f"{name}.png") for name in ("top_before", "top_after", "top_goal")
    ]
    if all(p.is_file() for _, p in tops):
        from PIL import Image

        caps = {
            "top_before": "unshuffle start (before)",
            "top_after": "after execution",
            "top_goal": "goal (walkthrough)",
        }
        rep.section(
            "Top views: before, after, goal",
            ImageRow(
                [Figure(np.asarray(Image.open(p).convert("RGB")), caps[n], 300) for n, p in tops]
            ),
        )

    # --- walkthrough ------------------------------------------------------------------------
    if ep.has_recording("walkthrough"):
        wt = ep.open_recording("walkthrough")
        idx = np.unique(np.linspace(0, len(wt) - 1, min(n_walkthrough, len(wt))).astype(int))
        rep.section(
            f"Walkthrough ({len(wt)} frames)",
            ImageRow([Figure(wt.rgb(int(i)), f"frame {i}", 150) for i in idx]),
            Text("The agent explores the room in its goal state; the splat is trained on these."),
        )

    # --- goal renders beside observations, change masks --------------------------------------
    regions = _rows(ep, "detect", "regions.parquet", drop=("descriptor",))
    views = _goal_views(ep)
    if ep.has_recording("unshuffle"):
        un = ep.open_recording("unshuffle")
        frames = _frames_to_show(regions, len(un), n_pairs)
        figs = []
        for f in frames:
            obs = un.rgb(f)
            figs.append(Figure(obs, f"observed · frame {f}", 130))
            if views is not None and f < len(views):
                figs.append(Figure(views.rgb(f), f"goal render (splat) · frame {f}", 130))
            overlay = draw.to_rgb(obs)
            n_reg = 0
            for r in regions or []:
                if int(r["frame"]) != f or not r.get("kept", True):
                    continue
                m = _png_mask(r.get("mask_png"))
                if m is None:
                    continue
                col = (230, 25, 75) if r["side"] == "current" else (0, 130, 200)
                overlay = draw.overlay_mask(overlay, m, col, 0.55)
                n_reg += 1
            figs.append(Figure(overlay, f"change mask · {n_reg} regions · frame {f}", 130))
        note = (
            "Per frame: the observation, the goal splat rendered at the same pose, and the change "
            "mask. Red: object present now (current side); blue: present in the goal (goal "
            "side). Geometric profile: a point with no goal surface near it is current, a goal "
            "surface the camera now sees through is goal; foundation profile: the sign of "
            "observed minus rendered depth."
        )
        if regions is None:
            note += " (No detect stage output yet: run `splatr process`.)"
        rep.section(
            "Goal renders beside observations, with change masks", Text(note), ImageRow(figs)
        )

    # --- nodes and matches -------------------------------------------------------------------
    nodes = _rows(ep, "refine", "nodes.parquet", drop=("descriptor", "points")) or _rows(
        ep, "nodes", "nodes.parquet", drop=("descriptor", "points")
    )
    matches = _rows(ep, "match", "matches.parquet")
    if ep.has_recording("unshuffle") and nodes is not None:
        un = ep.open_recording("unshuffle")
        figs = []
        for n in [n for n in nodes if n.get("kept", True)][:16]:
            f = int(n["best_frame"])
            img = views.rgb(f) if (n["side"] == "goal" and views is not None) else un.rgb(f)
            img = draw.to_rgb(img)
            m = _png_mask(n.get("refined_mask_png") or n.get("best_mask_png"))
            col = draw.color(int(n["node_id"]))
            if m is not None:
                img = draw.overlay_mask(img, m, col, 0.5)
            h, w = img.shape[:2]
            draw.draw_box(img, _box_uv(n["best_bbox_px"], w, h), col)
            figs.append(Figure(img, f"{n['side']} node {n['node_id']} · {n['n_views']} views", 150))
        rep.section(
            f"Object nodes ({sum(1 for n in nodes if n.get('kept', True))} kept of {len(nodes)})",
            Text(
                "Each node on its best view; current-side nodes on the observation, goal-side "
                "nodes on the goal render."
            ),
            ImageRow(figs),
        )
    if matches is not None and ep.has_recording("unshuffle"):
        un = ep.open_recording("unshuffle")
        outcomes = {int(o["match_id"]): o for o in (result.outcomes if result else [])}
        blocks = []
        for m in matches[:10]:
            cur = draw.to_rgb(un.rgb(int(m["current_frame"])))
            h, w = cur.shape[:2]
            draw.draw_box(cur, _box_uv(m["current_bbox"], w, h), (230, 25, 75))
            gf = int(m["goal_frame"])
            goal = draw.to_rgb(views.rgb(gf) if views is not None else un.rgb(gf))
            draw.draw_box(goal, _box_uv(m["goal_bbox"], w, h), (0, 130, 200))
            st = outcomes.get(int(m["match_id"]), {}).get("status", "not executed")
            blocks.append(
                ImageRow(
                    [
                        Figure(
                            cur, f"match {m['match_id']} · now (frame {m['current_frame']})", 190
                        ),
                        Figure(
                            goal,
                            f"goal (frame {gf}) · {m['kind']} · "
                            f"sim {float(m['similarity']):.2f} · {st}",
                            190,
                        ),
                    ]
                )
            )
        rep.section(
            f"Matches ({len(matches)})",
            Text(
                "Hungarian matching of current and goal nodes, best first; the outcome is what "
                "execution did with each."
            ),
            *(blocks or [Text("No match was accepted.")]),
        )

    # --- action timeline ---------------------------------------------------------------------
    actions_p = ep.results_dir / "actions.json"
    if result is not None and actions_p.is_file():
        acts = json.loads(actions_p.read_text())
        rows, classes = [], []
        for o in result.outcomes:
            rows.append(
                [
                    o["match_id"],
                    o["kind"],
                    o["status"],
                    o["steps"],
                    o["views_tried"],
                    o["pixels_tried"],
                    o.get("place_mode") or "",
                    o.get("message", ""),
                ]
            )
            classes.append("ok" if o["status"] in ("placed", "opened") else "bad")
        timeline = _timeline_rows(acts)
        rep.section(
            f"Action timeline ({len(acts)} execution steps)",
            Table(
                ["match", "kind", "outcome", "steps", "views", "pixels", "place", "message"],
                rows,
                classes,
            ),
            Table(["steps", "match", "phase", "actions", "failed"], timeline),
        )

    # --- per-object (ground truth, scoring only) ----------------------------------------------
    if result is not None:
        rows = [
            [
                o["name"],
                o["category"],
                o["start_energy"],
                o["end_energy"],
                "fixed"
                if o["start_misplaced"] and not o["end_misplaced"]
                else (
                    "newly misplaced"
                    if o["newly_misplaced"]
                    else ("still misplaced" if o["end_misplaced"] else "in place")
                ),
            ]
            for o in result.objects
            if o["start_misplaced"] or o["end_misplaced"]
        ]
        rep.section(
            "Objects that changed (ground truth, scoring only)",
            Table(["object", "category", "start energy", "end energy", "state"], rows),
        )

    # --- timings -----------------------------------------------------------------------------
    t = dict(timings or {})
    if not t:
        from splatr_pipeline.evaluate import stage_seconds

        t = stage_seconds(ep)
        if result is not None:
            t["execute"] = result.seconds
    if t:
        rep.section(
            "Stage timings",
            Table(["stage", "seconds"], [[k, float(v)] for k, v in t.items()]),
            Text(f"Total {sum(t.values()):.1f} s."),
        )
    return rep


def _frames_to_show(regions: list[dict] | None, n_frames: int, k: int) -> list[int]:
    """Frames with the most kept change regions (ties: spread over the recording)."""
    if regions:
        counts: dict[int, int] = {}
        for r in regions:
            if r.get("kept", True):
                counts[int(r["frame"])] = counts.get(int(r["frame"]), 0) + 1
        best = sorted(counts, key=lambda f: (-counts[f], f))[:k]
        if best:
            return sorted(best)
    return sorted({int(i) for i in np.linspace(0, max(n_frames - 1, 0), k)})


def _timeline_rows(acts: list[dict[str, Any]]) -> list[list[Any]]:
    """Runs of consecutive steps with the same match and phase, summarised."""
    rows: list[list[Any]] = []
    cur: dict[str, Any] | None = None
    for a in acts:
        key = (a.get("match_id"), a.get("phase"))
        if cur is None or cur["key"] != key:
            if cur is not None:
                rows.append(_close(cur))
            cur = {"key": key, "first": a["step"], "last": a["step"], "kinds": {}, "failed": 0}
        cur["last"] = a["step"]
        k = a["action"]["kind"]
        cur["kinds"][k] = cur["kinds"].get(k, 0) + 1
        cur["failed"] += int(not a["success"])
    if cur is not None:
        rows.append(_close(cur))
    return rows


def _close(cur: dict[str, Any]) -> list[Any]:
    mid, phase = cur["key"]
    kinds = ", ".join(f"{k}×{n}" for k, n in cur["kinds"].items())
    return [
        f"{cur['first']}–{cur['last']}",
        "" if mid is None else mid,
        phase,
        kinds,
        cur["failed"],
    ]


def write_report(dataset: Dataset, episode_id: str, out: Path | None = None, **kw) -> Path:
    """Build and write the report; default path ``episodes/<id>/results/report.html``."""
    rep = build_report(dataset, episode_id, **kw)
    path = out or dataset.episode(episode_id).results_dir / REPORT_FILE
    return rep.write(path)
