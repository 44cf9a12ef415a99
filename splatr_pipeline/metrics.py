"""RoomR rearrangement metrics (the official 2023 challenge definitions), world-agnostic.

Pure functions on lists of :class:`splatr_data.types.ObjectState` (ground truth; metrics only).
Objects are paired by ``name``; the goal (walkthrough) list defines which objects count, an
object missing from a later list counts as broken, extra objects are ignored.

Per-object energy D in [0, 1] (``object_energy``), following the challenge's
``pose_difference_energy``:

- the current object is broken: D = 1;
- it is openable and not pickupable (drawers, fridges): D = 1 if |openness difference| > 0.2;
- otherwise D = 0.5 * max(1 - IoU / 0.5, 0) + 0.5 * (0 if IoU > 0 else min(d / 2 m, 1)), with
  IoU of the two oriented 3D boxes and d the smallest distance between a corner of one box and a
  corner of the other. IoU counts as 1 when the object moved < 1 cm and turned < 10 degrees.

An object is misplaced when D > 0. Episode metrics (:func:`episode_metrics`) compare the goal,
the start of the unshuffle phase and its end, as the challenge's ``UnshuffleTask.metrics``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from splatr_data.errors import ConfigError, DataError
from splatr_data.types import ObjectState
from splatr_pipeline import geometry

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EnergyConfig:
    """Settings of the pose-difference energy; the defaults are the challenge's.

    ``iou`` picks the box IoU: "exact" (convex polytope intersection) or "sampled" (the official
    13^3-point estimate). ``rotation`` picks the angle compared with ``same_pose_rotation_deg``:
    "official" (allenact's ``angle_between_rotations``: L1 norm of the rotation vector times
    180/(2 pi), half the true angle about a principal axis) or "geodesic" (the true angle).
    Both are computed from the true relative rotation, so they hold in any frame. The official
    code rebuilds rotations from Unity's Euler angles in scipy's "xyz" order rather than
    Unity's z-x-y; the two agree for changes about the vertical axis of an upright object
    (the common case) and can differ by up to a factor sqrt(2) for tilted objects.
    """

    iou_threshold: float = 0.5
    openness_tolerance: float = 0.2
    position_barrier_m: float = 2.0
    same_pose_position_m: float = 0.01
    same_pose_rotation_deg: float = 10.0
    iou: Literal["exact", "sampled"] = "exact"
    iou_samples_per_axis: int = 13
    rotation: Literal["official", "geodesic"] = "official"

    def __post_init__(self) -> None:
        if self.iou not in ("exact", "sampled"):
            raise ConfigError(f"EnergyConfig.iou must be 'exact' or 'sampled', not {self.iou!r}")
        if self.rotation not in ("official", "geodesic"):
            raise ConfigError(
                f"EnergyConfig.rotation must be 'official' or 'geodesic', not {self.rotation!r}"
            )


DEFAULT_ENERGY = EnergyConfig()


@dataclass(frozen=True)
class PoseDiff:
    """How a current object state differs from its goal (the challenge's ``compare_poses``).

    All fields but ``broken`` are None when the current object is broken; ``openness_diff`` is
    None for objects without openness.
    """

    broken: bool
    iou: float | None
    openness_diff: float | None
    position_dist_m: float | None
    rotation_dist_deg: float | None


def _rotation_dist(goal: ObjectState, cur: ObjectState, config: EnergyConfig) -> float:
    if config.rotation == "official":
        return geometry.official_rotation_distance_deg(goal.rotation_wxyz, cur.rotation_wxyz)
    return geometry.geodesic_angle_deg(goal.rotation_wxyz, cur.rotation_wxyz)


def box_iou(goal_corners: np.ndarray, cur_corners: np.ndarray, config: EnergyConfig) -> float:
    """IoU of two boxes given by corners; 0 (with a warning) if a box is degenerate, as the
    official code does."""
    try:
        if config.iou == "sampled":
            return geometry.iou_sampled(goal_corners, cur_corners, n=config.iou_samples_per_axis)
        return geometry.iou_exact(goal_corners, cur_corners)
    except geometry.GeometryError as exc:
        log.warning("could not compute a box IoU, taking 0: %s", exc)
        return 0.0


def compare_states(
    goal: ObjectState, cur: ObjectState, config: EnergyConfig = DEFAULT_ENERGY
) -> PoseDiff:
    """Compare one object's current state with its goal state."""
    if cur.broken:
        return PoseDiff(True, None, None, None, None)
    position_dist = float(
        np.linalg.norm(np.asarray(goal.position, float) - np.asarray(cur.position, float))
    )
    rotation_dist = _rotation_dist(goal, cur, config)
    if (
        position_dist < config.same_pose_position_m
        and rotation_dist < config.same_pose_rotation_deg
    ):
        iou = 1.0
    else:
        iou = box_iou(goal.box_corners, cur.box_corners, config)
    if goal.openness is None and cur.openness is None:
        openness_diff = None
    elif goal.openness is None or cur.openness is None:
        raise DataError(f"object {goal.name!r}: openness given in one state only")
    else:
        openness_diff = abs(float(goal.openness) - float(cur.openness))
    return PoseDiff(False, iou, openness_diff, position_dist, rotation_dist)


def object_energy(
    goal: ObjectState, cur: ObjectState | None, config: EnergyConfig = DEFAULT_ENERGY
) -> float:
    """Energy D in [0, 1] between an object's goal and current state (None: vanished = broken).

    A broken goal object is treated as unbroken, as the challenge does.
    """
    if cur is None:
        return 1.0
    diff = compare_states(goal, cur, config)
    if diff.broken:
        return 1.0
    if diff.openness_diff is not None and not goal.pickupable:
        return 1.0 if diff.openness_diff > config.openness_tolerance else 0.0
    assert diff.iou is not None
    iou_energy = max(1.0 - diff.iou / config.iou_threshold, 0.0)
    if diff.iou > 0:
        distance_energy = 0.0
    else:
        d = geometry.min_corner_distance(goal.box_corners, cur.box_corners)
        distance_energy = min(d / config.position_barrier_m, 1.0)
    return 0.5 * iou_energy + 0.5 * distance_energy


def _by_name(states: Sequence[ObjectState], what: str) -> dict[str, ObjectState]:
    out: dict[str, ObjectState] = {}
    for s in states:
        if s.name in out:
            raise DataError(f"{what} object states name {s.name!r} twice")
        out[s.name] = s
    return out


def energies(
    goal: Sequence[ObjectState],
    cur: Sequence[ObjectState],
    config: EnergyConfig = DEFAULT_ENERGY,
) -> dict[str, float]:
    """Energy of every goal object (by name, in goal order) against the current states."""
    cur_by_name = _by_name(cur, "current")
    return {g.name: object_energy(g, cur_by_name.get(g.name), config) for g in goal}


@dataclass(frozen=True)
class EpisodeMetrics:
    """The challenge's unshuffle metrics for one episode.

    ``prop_fixed`` (%Fixed) = fixed / initially misplaced (1 when none was misplaced);
    ``prop_fixed_strict`` (%FixedStrict) = prop_fixed, or 0 if any object became misplaced;
    ``success`` = 1 if the end energy is 0; ``prop_misplaced`` (Misplaced) = end misplaced /
    start misplaced and ``energy_prop`` (Energy Remaining) = end energy / start energy, None
    where the denominator is 0 (the challenge leaves them out). ``change_energy`` compares the
    end with the start of the unshuffle phase.
    """

    episode_id: str | None
    start_energy: float
    end_energy: float
    success: float
    prop_fixed: float
    prop_fixed_strict: float
    prop_misplaced: float | None
    energy_prop: float | None
    num_objects: int
    num_initially_misplaced: int
    num_fixed: int
    num_misplaced: int
    num_newly_misplaced: int
    num_broken: int
    change_energy: float
    num_changed: int
    object_energies_start: dict[str, float] = field(default_factory=dict)
    object_energies_end: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeMetrics:
        return cls(**d)


def episode_metrics(
    goal: Sequence[ObjectState],
    start: Sequence[ObjectState],
    end: Sequence[ObjectState],
    config: EnergyConfig = DEFAULT_ENERGY,
    *,
    episode_id: str | None = None,
) -> EpisodeMetrics:
    """Score one episode from its goal, unshuffle-start and unshuffle-end object states."""
    e_start = energies(goal, start, config)
    e_end = energies(goal, end, config)
    names = list(e_start)
    s = np.array([e_start[n] for n in names], dtype=np.float64)
    e = np.array([e_end[n] for n in names], dtype=np.float64)
    start_mis, end_mis = s > 0.0, e > 0.0
    n_init = int(start_mis.sum())
    n_fixed = n_init - int((start_mis & end_mis).sum())
    n_new = int((end_mis & ~start_mis).sum())
    prop_fixed = 1.0 if n_init == 0 else n_fixed / n_init
    start_energy, end_energy = float(s.sum()), float(e.sum())

    end_by_name = _by_name(end, "end")
    start_by_name = _by_name(start, "start")
    num_broken = sum(1 for n in names if n not in end_by_name or end_by_name[n].broken)
    # change: end against the unshuffle start, over the objects present at the start
    change = [
        object_energy(start_by_name[n], end_by_name.get(n), config)
        for n in names
        if n in start_by_name and not start_by_name[n].broken
    ]
    return EpisodeMetrics(
        episode_id=episode_id,
        start_energy=start_energy,
        end_energy=end_energy,
        success=float(end_energy == 0.0),
        prop_fixed=float(prop_fixed),
        prop_fixed_strict=float(prop_fixed if n_new == 0 else 0.0),
        prop_misplaced=float(end_mis.sum()) / n_init if n_init > 0 else None,
        energy_prop=end_energy / start_energy if start_energy > 0 else None,
        num_objects=len(names),
        num_initially_misplaced=n_init,
        num_fixed=n_fixed,
        num_misplaced=int(end_mis.sum()),
        num_newly_misplaced=n_new,
        num_broken=num_broken,
        change_energy=float(sum(change)),
        num_changed=int(sum(1 for c in change if c > 0.0)),
        object_energies_start=e_start,
        object_energies_end=e_end,
    )


@dataclass(frozen=True)
class AggregateMetrics:
    """Means over episodes (the paper's table). ``prop_misplaced`` and ``energy_prop`` average
    over the episodes that define them (``n_prop_misplaced``, ``n_energy_prop``)."""

    n_episodes: int
    success: float
    prop_fixed: float
    prop_fixed_strict: float
    prop_misplaced: float | None
    energy_prop: float | None
    start_energy: float
    end_energy: float
    num_initially_misplaced: float
    num_fixed: float
    num_newly_misplaced: float
    num_broken: float
    n_prop_misplaced: int
    n_energy_prop: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def table_row(self) -> dict[str, float | None]:
        """The paper's columns in percent: Success, %FixedStrict, %Fixed, Misplaced, Energy."""

        def pct(v: float | None) -> float | None:
            return None if v is None else 100.0 * v

        return {
            "success_pct": pct(self.success),
            "fixed_strict_pct": pct(self.prop_fixed_strict),
            "fixed_pct": pct(self.prop_fixed),
            "misplaced_pct": pct(self.prop_misplaced),
            "energy_remaining_pct": pct(self.energy_prop),
        }


def aggregate(episodes: Sequence[EpisodeMetrics]) -> AggregateMetrics:
    """Average episode metrics; raises ConfigError on an empty list."""
    if not episodes:
        raise ConfigError("no episode metrics to aggregate")

    def mean(key: str) -> float:
        return float(np.mean([getattr(m, key) for m in episodes]))

    def mean_defined(key: str) -> tuple[float | None, int]:
        vals = [getattr(m, key) for m in episodes if getattr(m, key) is not None]
        return (float(np.mean(vals)) if vals else None), len(vals)

    pm, n_pm = mean_defined("prop_misplaced")
    ep, n_ep = mean_defined("energy_prop")
    return AggregateMetrics(
        n_episodes=len(episodes),
        success=mean("success"),
        prop_fixed=mean("prop_fixed"),
        prop_fixed_strict=mean("prop_fixed_strict"),
        prop_misplaced=pm,
        energy_prop=ep,
        start_energy=mean("start_energy"),
        end_energy=mean("end_energy"),
        num_initially_misplaced=mean("num_initially_misplaced"),
        num_fixed=mean("num_fixed"),
        num_newly_misplaced=mean("num_newly_misplaced"),
        num_broken=mean("num_broken"),
        n_prop_misplaced=n_pm,
        n_energy_prop=n_ep,
    )


def is_misplaced(
    goal: ObjectState, cur: ObjectState | None, config: EnergyConfig = DEFAULT_ENERGY
) -> bool:
    """Misplaced means a positive energy."""
    return object_energy(goal, cur, config) > 0.0


__all__ = [
    "DEFAULT_ENERGY",
    "AggregateMetrics",
    "EnergyConfig",
    "EpisodeMetrics",
    "PoseDiff",
    "aggregate",
    "box_iou",
    "compare_states",
    "energies",
    "episode_metrics",
    "is_misplaced",
    "object_energy",
]
