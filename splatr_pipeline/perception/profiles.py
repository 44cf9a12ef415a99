"""Perception profiles: which models (or none) a run uses, chosen by name.

``foundation``: DINOv2 features, CLIP labels/descriptors, SAM masks (SplatR). ``geometric``: depth
residual + CIELAB change, colour-histogram and shape descriptors, GrabCut masks, no learned
weights. ``auto`` picks foundation wherever all its weights are present, else geometric.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from splatr_data.errors import ConfigError, ModelWeightsError, NotFoundError

log = logging.getLogger(__name__)

META_FILE = "perception.json"


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    needs_weights: bool


PROFILES: dict[str, Profile] = {
    "foundation": Profile("foundation", "DINOv2 + CLIP + SAM (SplatR)", True),
    "geometric": Profile("geometric", "depth/colour change, histograms + shape, GrabCut", False),
}


def missing_foundation_weights(
    *,
    dino_model: str = "facebook/dinov2-base",
    dino_path: str | None = None,
    clip_model: str = "ViT-B-16",
    clip_pretrained: str = "laion2b_s34b_b88k",
    clip_path: str | None = None,
    sam_variant: str = "vit_h",
    sam_path: str | None = None,
) -> list[str]:
    """One message per foundation model whose weights cannot be found (empty: all present)."""
    from splatr_pipeline.perception import models as m

    out = []
    if m.find_dinov2(dino_model, dino_path) is None:
        out.append(_message(lambda: m.load_dinov2(dino_model, dino_path)))
    if m.find_clip(clip_model, clip_pretrained, clip_path) is None:
        out.append(_message(lambda: m.load_clip(clip_model, clip_pretrained, clip_path)))
    if m.find_sam(sam_variant, sam_path) is None:
        out.append(_message(lambda: m.load_sam(sam_variant, sam_path)))
    return out


def _message(load: Any) -> str:
    try:
        load()
    except ModelWeightsError as exc:
        return str(exc)
    return "weights appeared while checking"


def resolve_profile(requested: str, **weights: Any) -> str:
    """The profile a run uses. ``foundation`` without weights raises ModelWeightsError (one line
    naming the expected paths); ``auto`` falls back to ``geometric`` then."""
    if requested not in (*PROFILES, "auto"):
        raise ConfigError(
            f"unknown perception profile {requested!r}; expected auto, {', '.join(PROFILES)}"
        )
    if requested == "geometric":
        return requested
    missing = missing_foundation_weights(**weights)
    if not missing:
        return "foundation"
    if requested == "foundation":
        raise ModelWeightsError("foundation profile: " + " | ".join(missing))
    log.info("perception profile auto → geometric (%s)", missing[0])
    return "geometric"


def write_meta(out_dir: Path, stage: str, profile: str, config: dict, **extra: Any) -> None:
    """``perception.json`` beside a stage's outputs: profile, config and models used."""
    doc = {"stage": stage, "profile": profile, "config": config, **extra}
    (Path(out_dir) / META_FILE).write_text(json.dumps(doc, indent=2, sort_keys=True, default=str))


def read_meta(stage_dir: Path) -> dict[str, Any]:
    p = Path(stage_dir) / META_FILE
    if not p.is_file():
        raise NotFoundError("perception stage output has no perception.json", p)
    return json.loads(p.read_text())


def inherit_profile(requested: str, upstream_dir: Path) -> str:
    """A downstream stage's profile: the upstream one, which an explicit choice must equal."""
    up = read_meta(upstream_dir)["profile"]
    if requested not in ("auto", up):
        raise ConfigError(
            f"perception profile {requested!r} differs from upstream {up!r} ({upstream_dir}); "
            "re-run features with the same profile"
        )
    return up
