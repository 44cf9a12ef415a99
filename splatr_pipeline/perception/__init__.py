"""Perception: from unshuffle frames and their goal renders to matched object changes.

Stages (``splatr process`` runs them after ``render``; each a ``run(ctx)`` in :mod:`.stages`,
configured by a frozen dataclass in :mod:`.config`, outputs cached as declared Parquet tables in
:mod:`.tables`):

``features``  compare each unshuffle frame with its goal view: DINOv2 patch-token cosine
              (foundation) or per-pixel depth residual + CIELAB ΔE (geometric).
``detect``    changed regions per frame (4-connected components), each with a side —
              "current" (observed nearer than the goal render: the object is there now) or
              "goal" (observed farther: it was there in the goal) — and a descriptor (CLIP
              embedding of the masked crop, or an HSV colour histogram); the CLIP filter drops
              regions labelled wall / plain surface / mirror / window.
``nodes``     regions merged across frames into same-side object nodes when
              δ·visual + (1−δ)·spatial > τ (spatial = nnratio of world points, cKDTree);
              running-mean descriptor, merge count, best view; nodes seen in too few frames or
              with too little support (visible but not detected) are dropped.
``refine``    mask of each node on its best view: SAM box prompt (±2 px) or GrabCut; duplicate
              pruning; the most central mask pixel for the agent.
``match``     current ↔ goal nodes, Hungarian or greedy above a similarity; kind "move" or
              "open" (the pair sits in place); then one "probe" row per changed node no open
              pair explains (a candidate openness change, tried by the executor after moves).

``matches.parquet`` (table ``perception_matches``), one row per match, best first:

================  =======================  =============================================
column            type                     meaning
================  =======================  =============================================
match_id          int32                    rank, 0 = most similar
kind              string                   "move" (pick up + put), "open" (openness) or
                                           "probe" (one node; the absent side's id is -1)
similarity        float32                  match similarity
displacement_m    float32                  distance of the two node centroids (m)
overlap           float32                  point-cloud overlap (share within 3 cm)
gap_m             float32                  closest distance between the two clouds (m)
current_node_id   int32                    node where the object is now
goal_node_id      int32                    node where it was in the goal
current_centroid  list<float32, 3>         world (z up, m) median of the current points
goal_centroid     list<float32, 3>         world median of the goal points
current_frame     int32                    unshuffle frame of the current node's best view
current_pixel     list<float32, 2>         (u, v) in [0, 1] of that frame: the most central
                                           pixel of the refined mask (act here)
current_bbox      list<int32, 4>           (x0, y0, x1, y1) px, x1/y1 exclusive
goal_frame        int32                    unshuffle frame whose *goal view* shows the
                                           goal node best (stand at that frame's pose)
goal_pixel        list<float32, 2>         (u, v) in [0, 1] in that goal view
goal_bbox         list<int32, 4>           box in that goal view
pair_match_id     int32                    probe: the move pairing its node (-1: none)
priority          float32                  probe: views the node was seen in (first: most)
current_points    list<list<float32, 3>>   open/probe: surface only now; move: node points
goal_points       list<list<float32, 3>>   open/probe: surface only in the goal (sensor
                                           depth of walkthrough / exploration in the box)
================  =======================  =============================================

``nodes.parquet`` (``perception_nodes_d<D>``; in the ``nodes`` and ``refine`` folders): node_id,
side, descriptor (D floats), merge_count, n_views, region_ids, frames, best_frame, best_bbox_px,
best_mask_png / refined_mask_png (1-bit PNG of the full frame), pixel, centroid, shape (3 PCA
extents + z extent, m), points (world, ≤ 4096, voxel 1 cm), other_points (the other side's
depth under the best mask), goal_evidence / current_evidence (walkthrough / exploration depth
inside the node's box), change_score (how much those differ; null: too few points), kept,
drop_reason, duplicate_of.
``regions.parquet`` (``perception_regions_d<D>``): region_id, frame, side, bbox_px, area_px,
score, median_residual_m, mask_png, label, label_score, kept, drop_reason, descriptor.
Each folder also holds ``perception.json`` (profile, full config, models with id / revision /
path / random_weights, counts, seconds).

Ground truth never enters: the stages read the recording through ``RecordingReader`` (which
exposes none) and the render stage's goal views; this package imports nothing from
``splatr_data.ground_truth`` (a test checks both).
"""
