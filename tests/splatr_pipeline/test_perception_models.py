"""Model loaders on random-weight models of the real architectures, saved the way real weights
are stored and loaded through the real loaders (transformers, open_clip, segment-anything)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from splatr_data.errors import ModelWeightsError
from splatr_pipeline.perception import models, testing
from splatr_pipeline.perception.profiles import resolve_profile


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    d = tmp_path_factory.mktemp("weights")
    return {
        "dino": testing.save_random_dinov2(d / "dinov2", "tiny"),
        "clip": testing.save_random_clip(d / "clip", "tiny"),
        "sam": testing.save_random_sam(d / "sam", "vit_b", "tiny"),
    }


@pytest.fixture(autouse=True)
def _empty_caches(tmp_path, monkeypatch):
    """No real cache can leak in: HF, torch.hub and splatr model folders point at empty dirs."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setattr("huggingface_hub.constants.HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("SPLATR_MODELS_DIR", str(tmp_path / "splatr"))


def test_missing_weights_fail_fast_naming_paths():
    t0 = time.perf_counter()
    with pytest.raises(ModelWeightsError, match="dinov2_vitb14_pretrain.pth"):
        models.load_dinov2("facebook/dinov2-base")
    with pytest.raises(ModelWeightsError, match="huggingface-cli download laion/CLIP-ViT-B-16"):
        models.load_clip("ViT-B-16", "laion2b_s34b_b88k")
    with pytest.raises(ModelWeightsError, match="sam_vit_h_4b8939.pth"):
        models.load_sam("vit_h")
    with pytest.raises(ModelWeightsError) as exc:
        resolve_profile("foundation")
    assert "\n" not in str(exc.value) and "SAM" in str(exc.value)
    assert resolve_profile("auto") == "geometric"
    assert time.perf_counter() - t0 < 10  # no download attempt, no retry loop


def test_random_weights_are_refused_by_a_real_run(weights):
    with pytest.raises(ModelWeightsError, match="random test weights"):
        models.load_dinov2("facebook/dinov2-small", weights["dino"])
    with pytest.raises(ModelWeightsError, match="random test weights"):
        models.load_clip(path=weights["clip"])
    with pytest.raises(ModelWeightsError, match="random test weights"):
        models.load_sam("vit_b", weights["sam"])


def test_dinov2_patch_grid_and_batching(weights):
    net, info = models.load_dinov2("facebook/dinov2-small", weights["dino"], allow_random=True)
    assert info.random_weights and info.revision
    rng = np.random.default_rng(0)
    imgs = rng.integers(0, 255, (3, 224, 224, 3), dtype=np.uint8)
    tok = models.dinov2_patch_tokens(net, imgs, 448)
    assert tuple(tok.shape) == (3, 32, 32, 64)  # 448 / 14 = 32 patches a side
    one = models.dinov2_patch_tokens(net, imgs[1:2], 448)
    assert np.allclose(one[0].numpy(), tok[1].numpy(), atol=1e-4)
    wide = models.dinov2_patch_tokens(net, rng.integers(0, 255, (1, 120, 160, 3), np.uint8), 224)
    assert tuple(wide.shape[1:3]) == (16, 21)  # short side 224, both multiples of 14
    # a different image gives different tokens (the weights are really loaded and used)
    assert not np.allclose(tok[0].numpy(), tok[1].numpy())


def test_dinov2_torch_hub_layout_matches_hf_layout(weights, tmp_path):
    import torch

    net, _ = models.load_dinov2("facebook/dinov2-small", weights["dino"], allow_random=True)
    sd = net.state_dict()
    hub = {
        "cls_token": sd["embeddings.cls_token"],
        "mask_token": sd["embeddings.mask_token"],
        "pos_embed": sd["embeddings.position_embeddings"],
        "patch_embed.proj.weight": sd["embeddings.patch_embeddings.projection.weight"],
        "patch_embed.proj.bias": sd["embeddings.patch_embeddings.projection.bias"],
        "norm.weight": sd["layernorm.weight"],
        "norm.bias": sd["layernorm.bias"],
        models.RANDOM_MARKER: True,
    }
    for i in range(net.config.num_hidden_layers):
        s, d = f"encoder.layer.{i}.", f"blocks.{i}."
        for p in ("weight", "bias"):
            hub[f"{d}norm1.{p}"] = sd[f"{s}norm1.{p}"]
            hub[f"{d}norm2.{p}"] = sd[f"{s}norm2.{p}"]
            hub[f"{d}mlp.fc1.{p}"] = sd[f"{s}mlp.fc1.{p}"]
            hub[f"{d}mlp.fc2.{p}"] = sd[f"{s}mlp.fc2.{p}"]
            hub[f"{d}attn.qkv.{p}"] = torch.cat(
                [sd[f"{s}attention.{k}_proj.{p}"] for k in ("q", "k", "v")]
            )
            hub[f"{d}attn.proj.{p}"] = sd[f"{s}attention.o_proj.{p}"]
        hub[f"{d}ls1.gamma"] = sd[f"{s}layer_scale1.lambda1"]
        hub[f"{d}ls2.gamma"] = sd[f"{s}layer_scale2.lambda1"]
    pth = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(hub, pth)
    with pytest.raises(ModelWeightsError):
        models.load_dinov2("facebook/dinov2-small", pth)
    net2, info = models.load_dinov2("facebook/dinov2-small", pth, allow_random=True)
    img = np.random.default_rng(1).integers(0, 255, (1, 112, 112, 3), dtype=np.uint8)
    a = models.dinov2_patch_tokens(net, img, 112).numpy()
    b = models.dinov2_patch_tokens(net2, img, 112).numpy()
    # equal up to float noise of the attention kernel; a wrong key mapping changes values by O(1)
    assert np.abs(a - b).max() < 5e-3 and info.path == str(pth)


def test_clip_loads_real_weights_from_folder(weights, tmp_path):
    from PIL import Image

    clip = models.load_clip(path=weights["clip"], allow_random=True)
    again = models.load_clip(path=weights["clip"], allow_random=True)
    other = models.load_clip(
        path=testing.save_random_clip(tmp_path / "c2", "tiny", seed=5), allow_random=True
    )
    rng = np.random.default_rng(0)
    ims = [Image.fromarray(rng.integers(0, 255, (40, 30, 3), dtype=np.uint8)) for _ in range(3)]
    e = clip.encode_images(ims)
    t = clip.encode_texts(["a photo of a mug", "a photo of a wall"])
    assert e.shape == (3, 64) and t.shape == (2, 64)
    assert np.allclose(np.linalg.norm(e, axis=1), 1, atol=1e-5)
    assert np.allclose(e, again.encode_images(ims), atol=1e-5)  # same file, same weights
    assert not np.allclose(e, other.encode_images(ims), atol=1e-3)  # weights come from the file


def test_sam_box_prompt_gives_a_full_frame_mask(weights):
    pred, info = models.load_sam("vit_b", weights["sam"], allow_random=True)
    assert info.model_id == "sam_vit_b"
    img = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    pred.set_image(img)
    m, scores, _ = pred.predict(box=np.array([20, 30, 80, 90], np.float32), multimask_output=False)
    assert m.shape == (1, 120, 160) and m.dtype == bool and scores.shape == (1,)


@pytest.mark.gpu
def test_dinov2_fp16_on_cuda_agrees_with_fp32(weights):
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        pytest.skip("no CUDA")
    img = np.random.default_rng(0).integers(0, 255, (2, 224, 224, 3), dtype=np.uint8)
    cpu, _ = models.load_dinov2("facebook/dinov2-small", weights["dino"], allow_random=True)
    gpu, _ = models.load_dinov2(
        "facebook/dinov2-small", weights["dino"], device="cuda", allow_random=True
    )
    assert next(gpu.parameters()).dtype == torch.float16
    a = models.dinov2_patch_tokens(cpu, img, 448).numpy()
    b = models.dinov2_patch_tokens(gpu, img, 448).cpu().numpy()
    cos = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    assert cos.min() > 0.99
