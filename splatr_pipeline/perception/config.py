"""Config dataclasses of the perception stages (``features``, ``detect``, ``nodes``, ``refine``,
``match``). Frozen, with defaults; ``dataclasses.asdict`` gives what the stage cache hashes and what
is saved beside every output.

Defaults follow SplatR's code (DESIGN.md) for the ``foundation`` profile. Fields prefixed ``geo_``
belong to the weight-free ``geometric`` profile and are ignored by the other one.
"""

from __future__ import annotations

from dataclasses import dataclass

# Labels that mark a region as background (SplatR drops a region whose best CLIP label is one).
BACKGROUND_LABELS: tuple[str, ...] = ("wall", "plain surface", "mirror", "window")

# Object names used as CLIP labels when a task gives none: RoomR's object types plus the
# household objects of the embedded world. Names only; no ground truth of any episode.
DEFAULT_OBJECT_LABELS: tuple[str, ...] = (
    "alarm clock",
    "apple",
    "basket",
    "book",
    "bottle",
    "bowl",
    "box",
    "bread",
    "cabinet",
    "candle",
    "cellphone",
    "cloth",
    "coffee machine",
    "cup",
    "drawer",
    "dish sponge",
    "egg",
    "fork",
    "fridge",
    "kettle",
    "key chain",
    "knife",
    "ladle",
    "laptop",
    "lettuce",
    "microwave",
    "mug",
    "newspaper",
    "pan",
    "pen",
    "pencil",
    "pepper shaker",
    "pillow",
    "plant",
    "plate",
    "pot",
    "potato",
    "remote control",
    "salt shaker",
    "soap bottle",
    "spatula",
    "spoon",
    "spray bottle",
    "statue",
    "teddy bear",
    "tissue box",
    "tomato",
    "towel",
    "vase",
    "watch",
    "wine bottle",
    "milk carton",
    "cereal box",
    "can",
    "butter",
    "cheese",
    "ketchup",
    "moka pot",
    "chocolate pudding",
    "orange juice",
    "tomato sauce",
    "alphabet soup",
    "mustard",
)


class _ProfileOptions:
    """``for_options`` for the stage runner: ``auto`` is resolved when the config is built
    (foundation where its weights are found, else geometric), so the saved config and the cache
    key name the profile actually used."""

    @classmethod
    def for_options(cls, *, profile: str = "auto", preset: str = "auto", device: str = "cpu"):
        from splatr_pipeline.perception.profiles import resolve_profile

        return cls(profile=resolve_profile(profile))


@dataclass(frozen=True)
class FeaturesConfig(_ProfileOptions):
    """Dense comparison of each unshuffle frame with its goal render.

    foundation: DINOv2 patch tokens of both images (resized to ``short_side`` px on the short
    side, multiple of 14), per-patch cosine similarity. geometric: per-pixel signed depth
    residual (observed - rendered, m) and CIELAB colour difference (ΔE76), where the splat covers
    the pixel (alpha >= ``geo_min_alpha``).
    """

    profile: str = "auto"  # "auto" | "foundation" | "geometric"
    frame_stride: int = 1
    dino_model: str = "facebook/dinov2-base"  # or "facebook/dinov2-small", or a local path
    dino_path: str | None = None  # local folder (HF layout) or torch.hub .pth checkpoint
    short_side: int = 448
    batch_size: int = 8
    save_tokens: bool = False  # tokens are ~1.5 MB per frame and side at ViT-B/448 in fp16
    allow_random_weights: bool = False  # tests and timing only
    geo_min_alpha: float = 0.6
    geo_blur_sigma_px: float = 0.8


@dataclass(frozen=True)
class DetectConfig(_ProfileOptions):
    """Changed regions per frame, each with a side ("current" | "goal") and a descriptor.

    Side: observed depth nearer than rendered → the object is there now ("current"); farther →
    it is there in the goal ("goal").
    """

    profile: str = "auto"
    similarity_threshold: float = 0.35  # foundation: patch changed when cosine < this
    min_bbox_side_px: int = 6  # regions whose bbox side is <= this are dropped
    min_side_depth_m: float = 0.01  # |median residual| below this → side undecided, dropped
    clip_model: str = "ViT-B-16"
    clip_pretrained: str = "laion2b_s34b_b88k"
    clip_path: str | None = None
    clip_filter: bool = True
    object_labels: tuple[str, ...] = DEFAULT_OBJECT_LABELS
    background_labels: tuple[str, ...] = BACKGROUND_LABELS
    allow_random_weights: bool = False
    batch_size: int = 32
    # geometric profile
    geo_depth_abs_m: float = 0.025  # residual threshold = abs + rel * rendered depth
    geo_depth_rel: float = 0.01
    geo_delta_e: float = 18.0  # CIELAB ΔE76 that, with half the depth threshold, marks a change
    geo_align_px: int = 2  # tolerated render/observation misalignment (px); splat edges blur
    geo_open_px: int = 1  # binary opening radius (removes thin misalignment bands)
    geo_min_area_px: int = 8
    geo_min_bbox_side_px: int = 2  # a drawer pulled out 12 cm at 4 m is a 4 px high sliver
    geo_max_area_frac: float = 0.35  # larger regions are render failures, not objects
    geo_hist_bins: tuple[int, int, int] = (8, 4, 4)  # HSV colour histogram bins
    #: 3D change test against the goal's own geometry, independent of the rendered depth:
    #: "pointcloud" (the walkthrough's fused voxel cloud, the splat's input), "splat" (the
    #: Gaussian means, each standing for its largest scale) or "off". Observed points farther
    #: than tol + tol_rel·depth from every goal point (and not behind the goal surface) are
    #: "current"; goal points more than carve + carve_rel·depth in front of the observed
    #: surface (now seen through) are "goal". Per side, ``geo_cloud_current`` /
    #: ``geo_cloud_goal`` say how it joins the render-residual masks: "off", "or", "only".
    #: "pointcloud", "only" on both sides since session 3: on 5 large-room dev episodes
    #: (official budget) %FixedStrict 4 → 47, false nodes 119 → 3 (docs/report/eval-dev-20.md)
    geo_cloud: str = "pointcloud"
    geo_cloud_current: str = "only"
    geo_cloud_goal: str = "only"
    #: a 0.018 m voxel cloud lies within 1.3 cm of 99.9 % of the observed pixels of an
    #: unchanged room (kitchen__dev__2), so 2 cm is already far
    geo_cloud_tol_m: float = 0.02
    geo_cloud_tol_rel: float = 0.0
    geo_cloud_carve_m: float = 0.02
    geo_cloud_carve_rel: float = 0.0
    geo_cloud_behind_tol_m: float = 0.03
    geo_cloud_align_px: int = 1  # observed-depth neighbourhood of the carve test (px)
    geo_cloud_close_px: int = 2
    geo_cloud_max_depth_m: float = 6.0
    geo_cloud_min_opacity: float = 0.5  # splat source: Gaussians below this are left out
    #: goal regions take their colour descriptor from the carved cloud points' colours (the
    #: walkthrough's pixels of what is gone) where they cover a quarter of it, not the render
    geo_cloud_goal_colour: bool = True


@dataclass(frozen=True)
class NodesConfig(_ProfileOptions):
    """Regions merged across frames into object nodes, per side.

    A region joins the best same-side node when δ·visual + (1−δ)·spatial > τ, visual = cosine of
    descriptors, spatial = share of the region's points with a node point within
    ``nn_radius_m``. Points come from observed depth (current side) or rendered depth (goal side).
    """

    profile: str = "auto"
    delta: float = 1.0  # SplatR: δ = 1 (visual only)
    tau: float = 0.85
    nn_radius_m: float = 0.025
    voxel_m: float = 0.01
    max_points: int = 4096
    min_views: int = 1  # nodes seen in fewer frames are dropped
    min_support: float = 0.0  # share of frames seeing a node that also detect it (0: off)
    support_tol_m: float = 0.05
    max_depth_m: float = 6.0
    geo_delta: float = 0.2
    geo_tau: float = 0.45
    geo_nn_radius_m: float = 0.04
    geo_min_views: int = 2
    #: 0.1 since session 3 (with the detect stage's 3D test few false regions remain, and
    #: small goal-side objects are detected in fewer of the frames that see them)
    geo_min_support: float = 0.1
    # the walkthrough's depth must confirm goal nodes and see through current nodes (no GT)
    geo_walkthrough_check: bool = True
    geo_walkthrough_tol_m: float = 0.03
    #: 0.2 since session 2: every measured table (tiny and large rooms, dev episodes) and the
    #: demo's trained splat did best there (session 1's 0.7 suited its older node stage)
    geo_walkthrough_min_score: float = 0.2
    geo_centroid_gate: float = 0.5  # merge only if centroids are closer than gate·mean size + 5 cm
    #: points kept of the other side's surface under a node's best-view mask (``other_points``:
    #: what the place looked like in the other state; the openness probes compare against it)
    other_max_points: int = 1024
    #: box evidence (``goal_evidence``/``current_evidence``/``change_score``): the walkthrough's
    #: and the exploration's depth inside each node's box, every ``evidence_stride_px`` pixel,
    #: box inflated by ``evidence_margin_m``; points closer than ``evidence_tol_m`` count as the
    #: same surface; fewer than ``evidence_min_points`` on a side leaves the score null
    evidence: bool = True
    evidence_stride_px: int = 4
    evidence_margin_m: float = 0.03
    evidence_tol_m: float = 0.025
    evidence_min_points: int = 30
    evidence_max_points: int = 1024


@dataclass(frozen=True)
class RefineConfig(_ProfileOptions):
    """Mask of each node on its best view (SAM box prompt, or GrabCut), then duplicate pruning."""

    profile: str = "auto"
    sam_variant: str = "vit_h"  # "vit_h" | "vit_l" | "vit_b"
    sam_path: str | None = None
    box_margin_px: int = 2
    duplicate_cosine: float = 0.8
    allow_random_weights: bool = False
    geo_grabcut_iters: int = 3
    geo_duplicate_overlap: float = 0.5  # same-side nodes whose clouds overlap more are merged
    geo_duplicate_max_centroid_m: float = 0.1  # ... and whose centroids are this close


@dataclass(frozen=True)
class MatchConfig(_ProfileOptions):
    """Current ↔ goal node matching, category-agnostic.

    Similarity: descriptor cosine (foundation); colour + shape (geometric). ``kind`` is "open"
    when the pair sits in place (the two clouds come within ``open_max_gap_m`` of each other and
    their centroids within ``open_max_displacement_m``), else "move".
    """

    profile: str = "auto"
    method: str = "hungarian"  # "hungarian" | "greedy"
    min_similarity: float = 0.6
    open_max_displacement_m: float = 0.6
    open_max_gap_m: float = 0.15
    overlap_radius_m: float = 0.03
    #: colour vs 3D shape; the goal side's shape comes from rendered depth, noisy where the
    #: splat is untrained (0.9 chosen on tiny dev episodes: right moves 13 → 14 of 18)
    geo_colour_weight: float = 0.9
    geo_min_similarity: float = 0.45
    #: also list every kept node that no "open" pair explains as a "probe": a candidate
    #: openness change (a drawer opened or closed is a change on one side only), which the
    #: executor tries after the moves
    probes: bool = True
    #: points kept per side of an open/probe row (the executor's evidence)
    evidence_max_points: int = 1024
    #: probe only nodes whose box looks different in the walkthrough and the exploration
    #: (``change_score`` of the nodes stage at least this; unknown scores are probed)
    probe_min_change: float = 0.3
    #: match only nodes whose box evidence differs at least this much (0: off; unknown kept):
    #: most false goal nodes of an untrained splat have a box that looks the same in the
    #: walkthrough and the exploration (score 0); 0.05 was chosen on tiny and livingroom dev
    #: episodes (right moves 9 → 13 of 18 tiny, false moves 11 → 4)
    #: 0.0 (off) since session 3: with the 3D change test the false goal nodes it was for are
    #: gone, and it dropped right ones (kitchen__dev__2's milk: 0.047)
    min_change: float = 0.0
    #: geometric: describe colours from the sensor images where the nodes' points are seen
    #: (walkthrough for goal nodes, exploration for current nodes) instead of the detect
    #: stage's histograms (goal side from renders); ``geo_hist_bins`` as in DetectConfig
    geo_sensor_colour: bool = False
    geo_hist_bins: tuple[int, int, int] = (8, 4, 4)
    #: a move row carries this many of each node's points (the executor picks on them)
    move_max_points: int = 256
    #: evidence points this close to a point of the other state are the unchanged surface
    evidence_tol_m: float = 0.025


CONFIGS = {
    "features": FeaturesConfig,
    "detect": DetectConfig,
    "nodes": NodesConfig,
    "refine": RefineConfig,
    "match": MatchConfig,
}
