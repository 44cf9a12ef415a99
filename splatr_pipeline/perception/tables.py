"""Declared Parquet schemas of the perception stages (see the package docstring for columns).

Descriptor width differs by profile (CLIP ViT-B-16: 512; geometric HSV histogram: 128), so the
region and node specs are built for a width: ``regions_spec(dim)``, ``nodes_spec(dim)``.
"""

from __future__ import annotations

import pyarrow as pa

from splatr_data.tables import TableSpec, embedding

VEC2 = pa.list_(pa.float32(), 2)
VEC3 = pa.list_(pa.float32(), 3)
BBOX = pa.list_(pa.int32(), 4)  # x0, y0, x1, y1 in pixels, x1/y1 exclusive

FRAMES = TableSpec(
    "perception_frames",
    "1",
    pa.schema(
        [
            ("frame", pa.int32()),
            ("profile", pa.string()),
            ("grid_h", pa.int32()),
            ("grid_w", pa.int32()),
            ("mean_similarity", pa.float32()),  # foundation: mean patch cosine; geometric: null
            ("changed_fraction", pa.float32()),  # share of patches/pixels flagged changed
            ("valid_fraction", pa.float32()),  # share of pixels the splat covers with depth
        ]
    ),
)


def regions_spec(dim: int) -> TableSpec:
    return TableSpec(
        f"perception_regions_d{dim}",
        "1",
        pa.schema(
            [
                ("region_id", pa.int32()),
                ("frame", pa.int32()),
                ("side", pa.string()),  # "current" | "goal"
                ("bbox_px", BBOX),
                ("area_px", pa.int32()),
                ("score", pa.float32()),
                ("median_residual_m", pa.float32()),  # observed − rendered depth, m
                ("mask_png", pa.binary()),  # full-frame 1-bit PNG
                ("label", pa.string()),  # best CLIP label ("" in the geometric profile)
                ("label_score", pa.float32()),  # null in the geometric profile
                ("kept", pa.bool_()),
                ("drop_reason", pa.string()),
                ("descriptor", embedding(dim)),
            ]
        ),
    )


def nodes_spec(dim: int) -> TableSpec:
    return TableSpec(
        f"perception_nodes_d{dim}",
        "2",
        pa.schema(
            [
                ("node_id", pa.int32()),
                ("side", pa.string()),
                ("descriptor", embedding(dim)),  # running mean of the regions' descriptors
                ("merge_count", pa.int32()),  # regions merged into the node
                ("n_views", pa.int32()),  # distinct frames
                ("region_ids", pa.list_(pa.int32())),
                ("frames", pa.list_(pa.int32())),
                ("best_frame", pa.int32()),
                ("best_bbox_px", BBOX),
                ("best_mask_png", pa.binary()),
                ("refined_mask_png", pa.binary()),
                ("pixel", VEC2),  # (u, v) in [0, 1]: most central pixel of the refined mask
                ("centroid", VEC3),  # world, m (median of the points)
                ("shape", pa.list_(pa.float32(), 4)),  # 3 PCA extents + z extent, m
                ("points", pa.list_(VEC3)),  # world points, voxel down-sampled, m
                # the other side's surface under the best view's mask (current node: the goal
                # render's depth; goal node: the observed depth), world, m: what the place
                # looked like in the other state (openness probes compare against it)
                ("other_points", pa.list_(VEC3)),
                # sensor depth inside the node's box (its points and other_points, inflated):
                # from the walkthrough (the goal state) and from the unshuffle exploration (the
                # state now), world, m; and how much they differ (share of points without a
                # counterpart on the other side, the larger of both ways; null: too few points)
                ("goal_evidence", pa.list_(VEC3)),
                ("current_evidence", pa.list_(VEC3)),
                ("change_score", pa.float32()),
                ("kept", pa.bool_()),
                ("drop_reason", pa.string()),
                ("duplicate_of", pa.int32()),  # node kept in its place, −1 if none
            ]
        ),
    )


MATCHES = TableSpec(
    "perception_matches",
    "2",
    pa.schema(
        [
            ("match_id", pa.int32()),  # 0 = most similar
            # "move" | "open" (a pair in place) | "probe" (a node no move explains: a candidate
            # openness change, tried by the executor; node ids of the absent side are -1)
            ("kind", pa.string()),
            ("similarity", pa.float32()),
            ("displacement_m", pa.float32()),  # distance of the two centroids
            ("overlap", pa.float32()),  # point-cloud overlap of the two nodes
            ("gap_m", pa.float32()),  # closest distance between the two clouds
            ("current_node_id", pa.int32()),
            ("goal_node_id", pa.int32()),
            ("current_centroid", VEC3),
            ("goal_centroid", VEC3),
            ("current_frame", pa.int32()),
            ("current_pixel", VEC2),
            ("current_bbox", BBOX),
            ("goal_frame", pa.int32()),
            ("goal_pixel", VEC2),
            ("goal_bbox", BBOX),
            # probe: the move match that already pairs this node (-1: none); the probe runs only
            # where that move was not carried out
            ("pair_match_id", pa.int32()),
            ("priority", pa.float32()),  # probes: larger first (views the node was seen in)
            # open/probe: the surface only now / only in the goal (world, m), the executor keeps
            # the openness whose view agrees with the goal surface; move: the two nodes' points
            ("current_points", pa.list_(VEC3)),
            ("goal_points", pa.list_(VEC3)),
        ]
    ),
)
