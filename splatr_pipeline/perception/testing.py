"""Random-weight models of the real architectures, saved the way real weights are stored, for
tests and timing benchmarks only. Each carries the ``splatr_random_weights`` marker, so a real
run refuses it (see :mod:`splatr_pipeline.perception.models`).

Sizes: ``tiny`` (seconds on a CPU, for tests) or ``full`` (the architectures a real run uses:
DINOv2 ViT-B/14, CLIP ViT-B-16, SAM vit_h/vit_b; for timing).
"""

from __future__ import annotations

import json
from pathlib import Path

from splatr_pipeline.perception.models import RANDOM_MARKER, SAM_CHECKPOINTS, sam_sidecar

DINO_SIZES = {
    "tiny": {"hidden_size": 64, "num_hidden_layers": 2, "num_attention_heads": 2},
    "small": {"hidden_size": 384, "num_hidden_layers": 12, "num_attention_heads": 6},
    "base": {"hidden_size": 768, "num_hidden_layers": 12, "num_attention_heads": 12},
}
CLIP_TINY_CFG = {
    "embed_dim": 64,
    "vision_cfg": {"image_size": 64, "layers": 2, "width": 64, "head_width": 32, "patch_size": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 64, "heads": 2, "layers": 2},
}
SAM_TINY_ARCH = {"embed_dim": 64, "depth": 2, "num_heads": 2, "global_attn": [1], "img_size": 256}


def save_random_dinov2(folder: Path, size: str = "tiny", seed: int = 0) -> Path:
    """A random ``Dinov2Model`` saved with ``save_pretrained`` (HF layout), marked random."""
    import torch
    from transformers import Dinov2Config, Dinov2Model

    torch.manual_seed(seed)
    cfg = Dinov2Config(**DINO_SIZES[size], patch_size=14, image_size=518)
    setattr(cfg, RANDOM_MARKER, True)
    Dinov2Model(cfg).save_pretrained(str(folder))
    return Path(folder)


def save_random_clip(folder: Path, size: str = "tiny", seed: int = 0) -> Path:
    """A random open_clip model as an HF-layout folder (open_clip_config.json + safetensors)."""
    import open_clip
    import torch
    from safetensors.torch import save_file

    torch.manual_seed(seed)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if size == "tiny":
        model_cfg = CLIP_TINY_CFG
    else:
        model_cfg = open_clip.get_model_config("ViT-B-16")
    cfg = {
        "model_cfg": model_cfg,
        "preprocess_cfg": {
            "mean": [0.48145466, 0.4578275, 0.40821073],
            "std": [0.26862954, 0.26130258, 0.27577711],
        },
        RANDOM_MARKER: True,
    }
    (folder / "open_clip_config.json").write_text(json.dumps(cfg, indent=2))
    model = open_clip.create_model(f"local-dir:{folder}", pretrained=None, load_weights=False)
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(folder / "open_clip_model.safetensors"), metadata={RANDOM_MARKER: "true"})
    return folder


def save_random_sam(
    folder: Path, variant: str = "vit_b", size: str = "tiny", seed: int = 0
) -> Path:
    """A random SAM checkpoint under the variant's official file name plus a marker sidecar.

    ``tiny`` is SAM's own modules at a small encoder and 256² input (the sidecar holds the
    architecture); ``full`` is ``sam_model_registry[variant]()`` at 1024²."""
    import torch

    torch.manual_seed(seed)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / SAM_CHECKPOINTS[variant]
    meta: dict = {RANDOM_MARKER: True}
    if size == "tiny":
        from splatr_pipeline.perception.models import build_sam_arch

        sam = build_sam_arch(**SAM_TINY_ARCH)
        meta["arch"] = SAM_TINY_ARCH
    else:
        from segment_anything import sam_model_registry

        sam = sam_model_registry[variant]()
    torch.save(sam.state_dict(), path)
    sam_sidecar(path).write_text(json.dumps(meta))
    return path
