"""Loaders of the foundation profile's models: DINOv2 (transformers), CLIP (open_clip), SAM
(segment-anything). Offline only: weights come from a local path or an already populated
Hugging Face / torch.hub cache; nothing is ever downloaded (``local_files_only`` everywhere), so a
missing model fails at once with :class:`ModelWeightsError` naming the paths that were tried.

Random weights are for tests and timing only. Such weights carry the marker
``splatr_random_weights`` (a config field for DINOv2 and CLIP folders, a state-dict key for
checkpoint files, a JSON sidecar ``<checkpoint>.splatr.json`` for SAM); loading them raises unless
``allow_random=True``. Every loader returns a :class:`ModelInfo` whose fields are stamped into the
stage tables' metadata.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from splatr_data.errors import ModelWeightsError

log = logging.getLogger(__name__)

RANDOM_MARKER = "splatr_random_weights"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# transformers repo id → torch.hub checkpoint file name and architecture (dim, depth, heads)
DINOV2_VARIANTS: dict[str, tuple[str, int, int, int]] = {
    "facebook/dinov2-small": ("dinov2_vits14_pretrain.pth", 384, 12, 6),
    "facebook/dinov2-base": ("dinov2_vitb14_pretrain.pth", 768, 12, 12),
    "facebook/dinov2-large": ("dinov2_vitl14_pretrain.pth", 1024, 24, 16),
}
CLIP_HF_REPOS: dict[tuple[str, str], str] = {
    ("ViT-B-16", "laion2b_s34b_b88k"): "laion/CLIP-ViT-B-16-laion2B-s34B-b88K",
    ("ViT-B-32", "laion2b_s34b_b79k"): "laion/CLIP-ViT-B-32-laion2B-s34B-b79K",
}
SAM_CHECKPOINTS: dict[str, str] = {
    "vit_h": "sam_vit_h_4b8939.pth",
    "vit_l": "sam_vit_l_0b3195.pth",
    "vit_b": "sam_vit_b_01ec64.pth",
}
SAM_URL = "https://github.com/facebookresearch/segment-anything#model-checkpoints"


@dataclass(frozen=True)
class ModelInfo:
    """What was loaded: an id, a revision (HF commit or file fingerprint), the path, random?"""

    model_id: str
    revision: str
    path: str
    random_weights: bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def models_dir() -> Path:
    """Where splatr looks for checkpoint files: ``$SPLATR_MODELS_DIR`` or ~/.cache/splatr/models."""
    env = os.environ.get("SPLATR_MODELS_DIR")
    return Path(env) if env else Path.home() / ".cache" / "splatr" / "models"


def torch_hub_checkpoints_dir() -> Path:
    th = os.environ.get("TORCH_HOME")
    base = Path(th) if th else Path.home() / ".cache" / "torch"
    return base / "hub" / "checkpoints"


def file_fingerprint(path: Path) -> str:
    """sha256 (16 hex) of a file's size and its first and last MiB: cheap on multi-GB checkpoints."""
    h = hashlib.sha256()
    size = path.stat().st_size
    h.update(str(size).encode())
    with path.open("rb") as f:
        h.update(f.read(1 << 20))
        if size > 2 << 20:
            f.seek(-(1 << 20), os.SEEK_END)
            h.update(f.read(1 << 20))
    return h.hexdigest()[:16]


def _refuse_random(what: str, path: Path, allow_random: bool) -> None:
    if not allow_random:
        raise ModelWeightsError(
            f"{what} weights at {path} are random test weights (marked {RANDOM_MARKER}); "
            "a real run needs pretrained weights (test-only flag: allow_random_weights=True)"
        )
    log.warning("using RANDOM %s weights from %s (tests/timing only)", what, path)


def _hf_snapshot(repo_id: str) -> Path | None:
    """The cached snapshot folder of a HF repo, or None; never touches the network."""
    try:
        from huggingface_hub import snapshot_download

        return Path(snapshot_download(repo_id, local_files_only=True))
    except Exception:  # LocalEntryNotFoundError and friends: not cached
        return None


def _hf_cache_hint(repo_id: str) -> str:
    from huggingface_hub import constants

    return f"{constants.HF_HUB_CACHE}/models--{repo_id.replace('/', '--')}"


# --- DINOv2 ------------------------------------------------------------------------------------


def _dinov2_from_hub_state(state: dict[str, Any], dim: int, depth: int, heads: int) -> Any:
    """A transformers ``Dinov2Model`` holding a torch.hub (facebookresearch/dinov2) state dict."""
    import torch
    from transformers import Dinov2Config, Dinov2Model

    n_pos = state["pos_embed"].shape[1] - 1
    side = round(n_pos**0.5)
    cfg = Dinov2Config(
        hidden_size=dim,
        num_hidden_layers=depth,
        num_attention_heads=heads,
        patch_size=14,
        image_size=side * 14,
        layerscale_value=1.0,
    )
    model = Dinov2Model(cfg)
    new: dict[str, torch.Tensor] = {
        "embeddings.cls_token": state["cls_token"],
        "embeddings.mask_token": state["mask_token"].reshape(1, dim),
        "embeddings.position_embeddings": state["pos_embed"],
        "embeddings.patch_embeddings.projection.weight": state["patch_embed.proj.weight"],
        "embeddings.patch_embeddings.projection.bias": state["patch_embed.proj.bias"],
        "layernorm.weight": state["norm.weight"],
        "layernorm.bias": state["norm.bias"],
    }
    for i in range(depth):
        src, dst = f"blocks.{i}.", f"encoder.layer.{i}."
        for a, b in (("norm1", "norm1"), ("norm2", "norm2"), ("mlp.fc1", "mlp.fc1")):
            for p in ("weight", "bias"):
                new[f"{dst}{b}.{p}"] = state[f"{src}{a}.{p}"]
        for p in ("weight", "bias"):
            new[f"{dst}mlp.fc2.{p}"] = state[f"{src}mlp.fc2.{p}"]
            q, k, v = state[f"{src}attn.qkv.{p}"].chunk(3, dim=0)
            new[f"{dst}attention.q_proj.{p}"] = q
            new[f"{dst}attention.k_proj.{p}"] = k
            new[f"{dst}attention.v_proj.{p}"] = v
            new[f"{dst}attention.o_proj.{p}"] = state[f"{src}attn.proj.{p}"]
        new[f"{dst}layer_scale1.lambda1"] = state[f"{src}ls1.gamma"]
        new[f"{dst}layer_scale2.lambda1"] = state[f"{src}ls2.gamma"]
    missing, unexpected = model.load_state_dict(new, strict=False)
    if missing or unexpected:
        raise ModelWeightsError(
            f"torch.hub DINOv2 checkpoint does not fit: missing {missing[:3]}, extra {unexpected[:3]}"
        )
    return model


def load_dinov2(
    model: str = "facebook/dinov2-base",
    path: str | Path | None = None,
    *,
    device: str = "cpu",
    allow_random: bool = False,
) -> tuple[Any, ModelInfo]:
    """DINOv2 as a transformers ``Dinov2Model`` in eval mode, fp16 on CUDA, fp32 on CPU.

    Looked up in order: ``path`` (a HF-layout folder with config.json, or a torch.hub ``.pth``),
    ``model`` as a local folder, the HF cache (``model`` as repo id), the torch.hub checkpoints
    folder. Raises ModelWeightsError naming the tried paths when none exists.
    """
    candidates, tried = _dinov2_candidates(model, path)
    snap = _hf_snapshot(model) if "/" in model and not Path(model).exists() else None
    for cand in candidates:
        if cand.exists():
            import torch  # only once there is something to load
            from transformers import Dinov2Model
        if cand.is_dir() and (cand / "config.json").is_file():
            cfg = json.loads((cand / "config.json").read_text())
            is_random = bool(cfg.get(RANDOM_MARKER, False))
            if is_random:
                _refuse_random("DINOv2", cand, allow_random)
            net = Dinov2Model.from_pretrained(str(cand), local_files_only=True)
            revision = cand.name if snap is not None and cand == snap else _dir_fingerprint(cand)
            info = ModelInfo(model, revision, str(cand), is_random)
            break
        if cand.is_file():
            state = torch.load(cand, map_location="cpu", weights_only=True)
            is_random = bool(state.pop(RANDOM_MARKER, False))
            if is_random:
                _refuse_random("DINOv2", cand, allow_random)
            dim = state["cls_token"].shape[-1]
            depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("blocks."))
            heads = next((v[3] for v in DINOV2_VARIANTS.values() if v[1] == dim), max(1, dim // 64))
            net = _dinov2_from_hub_state(state, dim, depth, heads)
            info = ModelInfo(model, file_fingerprint(cand), str(cand), is_random)
            break
        tried.append(str(cand))
    else:
        raise ModelWeightsError(
            f"DINOv2 weights for {model!r} not found (tried: {', '.join(tried) or 'nothing'}); "
            f"pre-fetch on a connected machine with `huggingface-cli download {model}` (HF cache) "
            "or pass a local folder/.pth via dino_path"
        )
    net.eval()
    dtype = torch.float16 if device.startswith("cuda") else torch.float32
    return net.to(device=device, dtype=dtype), info


def _dinov2_candidates(model: str, path: str | Path | None) -> tuple[list[Path], list[str]]:
    """Places DINOv2 weights may be, in lookup order, and cache hints for the error message."""
    tried: list[str] = []
    candidates: list[Path] = []
    if path is not None:
        candidates.append(Path(path))
    if Path(model).exists():
        candidates.append(Path(model))
    elif "/" in model:
        snap = _hf_snapshot(model)
        if snap is not None:
            candidates.append(snap)
        else:
            tried.append(_hf_cache_hint(model))
    hub = DINOV2_VARIANTS.get(model)
    if hub is not None:
        candidates.append(torch_hub_checkpoints_dir() / hub[0])
    return candidates, tried


def find_dinov2(model: str, path: str | Path | None = None) -> Path | None:
    """The first place DINOv2 weights exist (no loading), or None."""
    cands, _ = _dinov2_candidates(model, path)
    return next((c for c in cands if (c / "config.json").is_file() or c.is_file()), None)


def find_clip(model: str, pretrained: str, path: str | Path | None = None) -> Path | None:
    """The CLIP folder or checkpoint that :func:`load_clip` would use (no loading), or None."""
    if path is not None:
        p = Path(path)
        return p if (p / "open_clip_config.json").is_file() or p.is_file() else None
    repo = CLIP_HF_REPOS.get((model, pretrained))
    snap = _hf_snapshot(repo) if repo else None
    return snap if snap is not None and (snap / "open_clip_config.json").is_file() else None


def find_sam(variant: str, path: str | Path | None = None) -> Path | None:
    """The SAM checkpoint that :func:`load_sam` would use (no loading), or None."""
    return next((c for c in _sam_candidates(variant, path) if c.is_file()), None)


def _sam_candidates(variant: str, path: str | Path | None) -> list[Path]:
    name = SAM_CHECKPOINTS.get(variant, f"sam_{variant}.pth")
    cands = [Path(path)] if path is not None else []
    return [
        *cands,
        models_dir() / "sam" / name,
        models_dir() / name,
        torch_hub_checkpoints_dir() / name,
    ]


def _dir_fingerprint(folder: Path) -> str:
    weights = sorted(folder.glob("*.safetensors")) or sorted(folder.glob("*.bin"))
    return file_fingerprint(weights[0]) if weights else "unknown"


def dinov2_input_size(height: int, width: int, short_side: int, patch: int = 14) -> tuple[int, int]:
    """(H', W') with the short side ``short_side`` and both sides multiples of ``patch``."""
    s = short_side / min(height, width)
    return (
        max(patch, round(height * s / patch) * patch),
        max(patch, round(width * s / patch) * patch),
    )


def dinov2_patch_tokens(net: Any, rgb_batch: Any, short_side: int) -> Any:
    """Patch tokens [B, gh, gw, D] (float32, on the model's device) of uint8 images [B, H, W, 3].

    Images are resized (bicubic) to ``short_side`` on the short side, multiples of 14, and
    normalised with ImageNet statistics.
    """
    import torch
    from torch.nn import functional

    p = next(net.parameters())
    x = torch.as_tensor(rgb_batch).to(p.device).permute(0, 3, 1, 2).float() / 255.0
    h, w = dinov2_input_size(x.shape[2], x.shape[3], short_side, net.config.patch_size)
    x = functional.interpolate(x, size=(h, w), mode="bicubic", align_corners=False).clamp(0, 1)
    mean = torch.tensor(IMAGENET_MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    x = ((x - mean) / std).to(p.dtype)
    with torch.inference_mode():
        out = net(pixel_values=x).last_hidden_state
    n_reg = getattr(net.config, "num_register_tokens", 0) or 0
    tok = out[:, 1 + n_reg :, :]
    gh, gw = h // net.config.patch_size, w // net.config.patch_size
    return tok.reshape(tok.shape[0], gh, gw, tok.shape[-1]).float()


# --- CLIP --------------------------------------------------------------------------------------


@dataclass
class ClipBundle:
    """An open_clip model with its eval preprocessing and tokenizer."""

    model: Any
    preprocess: Any
    tokenizer: Any
    info: ModelInfo

    def encode_images(self, images: list[Any]) -> Any:
        """L2-normalised image embeddings [N, D] (float32 numpy) of PIL images."""
        import torch

        p = next(self.model.parameters())
        x = torch.stack([self.preprocess(im) for im in images]).to(p.device, p.dtype)
        with torch.inference_mode():
            e = self.model.encode_image(x).float()
        return torch.nn.functional.normalize(e, dim=-1).cpu().numpy()

    def encode_texts(self, texts: list[str]) -> Any:
        """L2-normalised text embeddings [N, D] (float32 numpy)."""
        import torch

        p = next(self.model.parameters())
        t = self.tokenizer(texts).to(p.device)
        with torch.inference_mode():
            e = self.model.encode_text(t).float()
        return torch.nn.functional.normalize(e, dim=-1).cpu().numpy()


def load_clip(
    model: str = "ViT-B-16",
    pretrained: str = "laion2b_s34b_b88k",
    path: str | Path | None = None,
    *,
    device: str = "cpu",
    allow_random: bool = False,
) -> ClipBundle:
    """open_clip model from a local folder (open_clip_config.json + weights: the HF layout), a
    checkpoint file, or the HF cache of the tag's repo. fp16 on CUDA."""
    tried: list[str] = []
    folder: Path | None = None
    ckpt: Path | None = None
    revision = ""
    repo = CLIP_HF_REPOS.get((model, pretrained))
    if path is not None:
        p = Path(path)
        if p.is_dir() and (p / "open_clip_config.json").is_file():
            folder = p
        elif p.is_file():
            ckpt = p
        else:
            tried.append(str(p))
    if folder is None and ckpt is None and repo is not None:
        snap = _hf_snapshot(repo)
        if snap is not None and (snap / "open_clip_config.json").is_file():
            folder, revision = snap, snap.name
        else:
            tried.append(_hf_cache_hint(repo))
    if folder is None and ckpt is None:
        raise ModelWeightsError(
            f"CLIP weights for {model}/{pretrained} not found (tried: {', '.join(tried) or '-'}); "
            f"pre-fetch with `huggingface-cli download {repo or '<open_clip hf repo>'}` or pass "
            "clip_path (a folder with open_clip_config.json or a checkpoint file)"
        )
    import open_clip
    import torch

    precision = "fp16" if device.startswith("cuda") else "fp32"
    if folder is not None:
        cfg = json.loads((folder / "open_clip_config.json").read_text())
        if not any(folder.glob(g) for g in ("*.safetensors", "*.bin", "*.pth")):
            raise ModelWeightsError(
                f"CLIP folder {folder} has open_clip_config.json but no weights file "
                "(open_clip_model.safetensors / open_clip_pytorch_model.bin)"
            )
        is_random = bool(cfg.get(RANDOM_MARKER, False))
        if is_random:
            _refuse_random("CLIP", folder, allow_random)
        net, _, preprocess = open_clip.create_model_and_transforms(
            f"local-dir:{folder}", precision=precision, device=device
        )
        tokenizer = open_clip.get_tokenizer(f"local-dir:{folder}")
        revision = revision or _dir_fingerprint(folder)
        info = ModelInfo(f"{model}/{pretrained}", revision, str(folder), is_random)
    else:
        assert ckpt is not None
        state = _load_state(ckpt)
        is_random = bool(state.pop(RANDOM_MARKER, False))
        if is_random:
            _refuse_random("CLIP", ckpt, allow_random)
        net, _, preprocess = open_clip.create_model_and_transforms(model, pretrained=None)
        net.load_state_dict(state)
        net = net.to(device=device, dtype=torch.float16 if precision == "fp16" else torch.float32)
        tokenizer = open_clip.get_tokenizer(model)
        info = ModelInfo(f"{model}/{pretrained}", file_fingerprint(ckpt), str(ckpt), is_random)
    net.eval()
    return ClipBundle(net, preprocess, tokenizer, info)


def _load_state(path: Path) -> dict[str, Any]:
    import torch

    if path.suffix == ".safetensors":
        from safetensors import safe_open
        from safetensors.torch import load_file

        state = dict(load_file(str(path)))
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
        if meta.get(RANDOM_MARKER) == "true":
            state[RANDOM_MARKER] = True
        return state
    state = torch.load(path, map_location="cpu", weights_only=True)
    if "state_dict" in state:
        extra = {RANDOM_MARKER: state.get(RANDOM_MARKER, False)}
        state = {k.removeprefix("module."): v for k, v in state["state_dict"].items()} | extra
    return state


# --- SAM ---------------------------------------------------------------------------------------


def sam_sidecar(checkpoint: Path) -> Path:
    return checkpoint.with_name(checkpoint.name + ".splatr.json")


def load_sam(
    variant: str = "vit_h",
    path: str | Path | None = None,
    *,
    device: str = "cpu",
    allow_random: bool = False,
) -> tuple[Any, ModelInfo]:
    """A ``segment_anything.SamPredictor`` for ``variant`` (vit_h | vit_l | vit_b).

    The checkpoint is ``path`` or ``SAM_CHECKPOINTS[variant]`` under :func:`models_dir` or the
    torch.hub checkpoints folder. Official checkpoints go through
    ``sam_model_registry[variant](checkpoint=...)``. A checkpoint with a sidecar
    ``<file>.splatr.json`` is a test model: the sidecar's ``arch`` (encoder depth/width, image
    size) builds SAM from segment-anything's own modules at that size.
    """
    if variant not in SAM_CHECKPOINTS:
        raise ModelWeightsError(
            f"unknown SAM variant {variant!r}; expected {sorted(SAM_CHECKPOINTS)}"
        )
    name = SAM_CHECKPOINTS[variant]
    cands = _sam_candidates(variant, path)
    ckpt = next((c for c in cands if c.is_file()), None)
    if ckpt is None:
        raise ModelWeightsError(
            f"SAM {variant} checkpoint not found (tried: {', '.join(map(str, cands))}); "
            f"download {name} from {SAM_URL} into {models_dir() / 'sam'} or pass sam_path"
        )
    from segment_anything import SamPredictor, sam_model_registry

    side = sam_sidecar(ckpt)
    meta = json.loads(side.read_text()) if side.is_file() else {}
    is_random = bool(meta.get(RANDOM_MARKER, False))
    if is_random:
        _refuse_random("SAM", ckpt, allow_random)
    if "arch" in meta:
        import torch

        sam = build_sam_arch(**meta["arch"])
        sam.load_state_dict(torch.load(ckpt, map_location="cpu", weights_only=True))
    else:
        sam = sam_model_registry[variant](checkpoint=str(ckpt))
    sam.eval().to(device)
    info = ModelInfo(f"sam_{variant}", file_fingerprint(ckpt), str(ckpt), is_random)
    return SamPredictor(sam), info


def build_sam_arch(
    embed_dim: int, depth: int, num_heads: int, global_attn: list[int], img_size: int = 1024
) -> Any:
    """SAM built from segment-anything's modules (as its ``_build_sam``) at any encoder size and
    image size; for small test models (the official sizes go through ``sam_model_registry``)."""
    from functools import partial

    import torch
    from segment_anything.modeling import (
        ImageEncoderViT,
        MaskDecoder,
        PromptEncoder,
        Sam,
        TwoWayTransformer,
    )

    emb = img_size // 16
    return Sam(
        image_encoder=ImageEncoderViT(
            depth=depth,
            embed_dim=embed_dim,
            img_size=img_size,
            mlp_ratio=4,
            norm_layer=partial(torch.nn.LayerNorm, eps=1e-6),
            num_heads=num_heads,
            patch_size=16,
            qkv_bias=True,
            use_rel_pos=True,
            global_attn_indexes=global_attn,
            window_size=14,
            out_chans=256,
        ),
        prompt_encoder=PromptEncoder(
            embed_dim=256,
            image_embedding_size=(emb, emb),
            input_image_size=(img_size, img_size),
            mask_in_chans=16,
        ),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(depth=2, embedding_dim=256, mlp_dim=2048, num_heads=8),
            transformer_dim=256,
            iou_head_depth=3,
            iou_head_hidden_dim=256,
        ),
        pixel_mean=[123.675, 116.28, 103.53],
        pixel_std=[58.395, 57.12, 57.375],
    )
