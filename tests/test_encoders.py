"""Encoders: frozen ImageNet RGB network, free-space depth pretraining (+ resume), panorama features, feature cache."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnrepro.config import load_profile
from vlnrepro.encoders import (
    DepthEncoder,
    DepthEncoderConfig,
    DepthPretrainConfig,
    FeatureCache,
    PanoramaEncoder,
    RGBEncoder,
    load_depth_encoder,
    make_depth_encoder,
    pretrain_depth_encoder,
    quantize_pose,
)
from vlnrepro.encoders.depth import direction_offsets
from vlnrepro.encoders.depth_pretrain import DepthDataset, ray_headings, train_free_space
from vlnrepro.encoders.rgb import INDOOR_IMAGENET_CLASSES
from vlnrepro.scenes.primitives import box_room

DATA = Path("../shared/data")
VIEWS = DATA / "mp3d_rgb_views"
TINY = DepthEncoderConfig(input_size=32, widths=(8, 16, 32, 64), feature_dim=64, n_directions=8)
TINY16 = DepthEncoderConfig(input_size=16, widths=(8, 16, 16, 32), feature_dim=32, n_directions=8, stem_pool=False)


@pytest.fixture(scope="module")
def rgb() -> RGBEncoder:
    return RGBEncoder()


def _images(n: int, res: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, res, res, 3), dtype=np.uint8)


# ---------------------------------------------------------------- RGB
def test_rgb_encoder_frozen_deterministic_and_any_resolution(rgb: RGBEncoder) -> None:
    assert all(not p.requires_grad for p in rgb.parameters())
    rgb.train()
    assert not rgb.training and not rgb.net.training
    for res, n in ((32, 3), (64, 3), (224, 2)):
        x = _images(n, res, seed=res)
        a, b = rgb(x), rgb(x)
        assert a.shape == (n, 1280) and a.dtype == torch.float32
        assert torch.equal(a, b)
        assert float(a.std()) > 0
    feats, logits = rgb(_images(2, 64), with_logits=True)
    assert feats.shape == (2, 1280) and logits.shape == (2, 1000)
    with pytest.raises(ValueError):
        rgb(np.zeros((2, 32, 32, 3), np.float32))


@pytest.mark.realdata
@pytest.mark.skipif(not VIEWS.exists(), reason="needs ../shared/data/mp3d_rgb_views")
def test_rgb_imagenet_classes_on_real_mp3d_views_are_indoor(rgb: RGBEncoder) -> None:
    from PIL import Image

    files = sorted(VIEWS.glob("*.png"))
    assert len(files) >= 10
    images = []
    for f in files:
        im = Image.open(f).convert("RGB")
        w, h = im.size
        side = min(w, h)
        im = im.crop(((w - side) // 2, (h - side) // 2, (w + side) // 2, (h + side) // 2)).resize((224, 224), Image.BILINEAR)
        images.append(np.asarray(im))
    _, logits = rgb(np.stack(images), with_logits=True)
    top5 = logits.topk(5, dim=1).indices.numpy()
    indoor = set(INDOOR_IMAGENET_CLASSES)
    # ImageNet ids 0..397 are animals; an indoor view should never look most like one.
    assert (top5[:, 0] >= 398).all(), top5[:, 0]
    assert all(indoor & set(row.tolist()) for row in top5), top5
    assert np.mean([row[0] in indoor for row in top5]) >= 0.75
    # A random-noise image does not look like a room: the check can fail.
    _, noise_logits = rgb(_images(4, 224, seed=1), with_logits=True)
    assert np.mean([int(i) in indoor for i in noise_logits.argmax(1)]) < 0.75


# ---------------------------------------------------------------- depth encoder
def test_depth_encoder_shapes_and_ray_conventions() -> None:
    model = make_depth_encoder(DepthEncoderConfig(), seed=0)
    n_params = sum(p.numel() for p in model.parameters())
    assert 0.5e6 <= n_params <= 2e6
    for res in (32, 64, 256):
        x = np.random.default_rng(res).uniform(0, 10, (3, res, res)).astype(np.float32)
        assert model(x).shape == (3, 256)
        assert model.predict_free_space(x).shape == (3, 16)
    off = direction_offsets(DepthEncoderConfig())
    assert np.allclose(off, -off[::-1]) and np.all(np.diff(off) > 0) and abs(off[0]) < math.pi / 4
    h = 0.3
    heads = ray_headings(h, DepthEncoderConfig())
    assert heads.shape == (12, 16)
    assert np.isclose(heads[0].mean(), h) and np.isclose(heads[1].mean(), h - math.pi / 6)  # view 1 is 30 deg clockwise
    assert heads[0, 0] > heads[0, -1]  # first ray = left image column = counter-clockwise = larger heading
    a, b = make_depth_encoder(TINY, seed=3), make_depth_encoder(TINY, seed=3)
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))


def _synthetic_data(n: int, res: int = 16, seed: int = 0) -> DepthDataset:
    """Walls at random distances per column block; free space = wall distance - 0.2 m."""
    rng = np.random.default_rng(seed)
    wall = rng.uniform(0.5, 6.0, (n, TINY.n_directions)).astype(np.float32)
    depth = np.repeat(np.repeat(wall[:, None, :], res, 1), res // TINY.n_directions, 2)
    return DepthDataset(depth, np.clip(wall - 0.2, 0, 5).astype(np.float32), np.arange(n) // 12, np.zeros(n, int))


def test_checkpoint_resume_matches_uninterrupted_run(tmp_path: Path) -> None:
    train, val = _synthetic_data(96), _synthetic_data(24, seed=1)
    cfg = DepthPretrainConfig(n_views=96, epochs=2, batch_size=16, checkpoint_every=2)
    full, s_full = train_free_space(train, val, TINY16, cfg, seed=5, checkpoint_path=tmp_path / "a.ckpt")
    _, s_part = train_free_space(train, val, TINY16, cfg, seed=5, checkpoint_path=tmp_path / "b.ckpt", max_steps=7)
    assert s_part["step"] == 7 and (tmp_path / "b.ckpt").exists()
    resumed, s_res = train_free_space(train, val, TINY16, cfg, seed=5, checkpoint_path=tmp_path / "b.ckpt")
    assert s_res["step"] == s_full["step"] == 12
    for (k, p), q in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(p, q), k
    assert s_res["history"] == s_full["history"]
    (tmp_path / "c.ckpt").write_bytes(b"not a checkpoint")  # an unreadable checkpoint is ignored, not fatal
    other, _ = train_free_space(train, val, TINY16, cfg, seed=6, checkpoint_path=tmp_path / "c.ckpt")
    assert not torch.equal(other.head.weight, full.head.weight)


def _box_scene(scene_id: str):
    rng = np.random.default_rng(int(scene_id[-1]))
    obstacles = []
    for _ in range(4):
        x, z = rng.uniform(0.5, 4.5, 2)
        w, d = rng.uniform(0.3, 0.9, 2)
        obstacles.append(((x, 0.0, z), (x + w, float(rng.uniform(0.4, 1.2)), z + d)))
    return box_room(5.5, 5.0, obstacles=obstacles, scene_id=scene_id)


def test_pretraining_on_box_rooms_beats_mean_baseline_and_loads_frozen(tmp_path: Path) -> None:
    profile = load_profile("smoke")
    cfg = DepthPretrainConfig(n_views=384, epochs=2, batch_size=32, lr=3e-3, checkpoint_every=5)
    out = tmp_path / "depth.pt"
    rec = pretrain_depth_encoder(profile, ["box_0", "box_1"], out, seed=0, scene_loader=_box_scene, encoder_config=TINY, pretrain_config=cfg)
    assert rec["complete"] and rec["n_views"] == 384 and rec["n_train_views"] + rec["n_val_views"] == 384
    assert rec["val_loss"] < rec["baseline_loss"], rec
    assert len(rec["history"]) == 2 and all(k in rec for k in ("train_loss", "seconds", "baseline_mae_m"))
    assert out.with_suffix(".json").exists()
    model = load_depth_encoder(out)
    assert isinstance(model, DepthEncoder) and not model.training
    assert all(not p.requires_grad for p in model.parameters())
    assert model(np.full((2, 32, 32), 3.0, np.float32)).shape == (2, TINY.feature_dim)
    again = pretrain_depth_encoder(profile, ["box_0", "box_1"], out, seed=0, scene_loader=_box_scene, encoder_config=TINY, pretrain_config=cfg)
    assert again == rec  # finished weights with the same spec are reused


# ---------------------------------------------------------------- panorama features
def test_panorama_encoder_shapes_batching_and_version(rgb: RGBEncoder) -> None:
    depth = make_depth_encoder(TINY, seed=0)
    enc = PanoramaEncoder(rgb, depth)
    rng = np.random.default_rng(0)
    panos = [{"rgb": _images(12, 32, seed=s), "depth": rng.uniform(0, 10, (12, 32, 32)).astype(np.float32)} for s in range(2)]
    one = enc.encode(panos[0])
    assert one["rgb"].shape == (12, 1280) and one["depth"].shape == (12, TINY.feature_dim)
    assert one["rgb"].dtype == np.float32 and one["depth"].dtype == np.float32
    both = enc.encode_batch(panos)
    for k in ("rgb", "depth"):
        np.testing.assert_allclose(both[0][k], one[k], rtol=1e-4, atol=1e-5)
    assert enc.dims == {"rgb": 1280, "depth": TINY.feature_dim}
    assert PanoramaEncoder(rgb, make_depth_encoder(TINY, seed=0)).version == enc.version
    assert PanoramaEncoder(rgb, make_depth_encoder(TINY, seed=1)).version != enc.version


# ---------------------------------------------------------------- feature cache
H0 = math.radians(28.6)


class _Counter:
    """compute_fn that records the (quantized) poses it was called with."""

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, float]] = []

    def __call__(self, position: np.ndarray, heading: float) -> dict[str, np.ndarray]:
        self.calls.append((position, heading))
        return {"rgb": np.full((12, 4), position[0] + heading, np.float32), "depth": np.arange(12 * 3, dtype=np.float32).reshape(12, 3)}


def test_quantize_pose() -> None:
    assert quantize_pose([1.234, 0.0, -2.0049], math.radians(12.34)) == ((123, 0, -200), 123)
    assert quantize_pose([0, 0, 0], 2 * math.pi)[1] == 0
    assert quantize_pose([0, 0, 0], -math.radians(0.1))[1] == 3599
    with pytest.raises(ValueError):
        quantize_pose([np.nan, 0, 0], 0.0)


def test_feature_cache_hits_misses_and_quantization(tmp_path: Path) -> None:
    fn = _Counter()
    cache = FeatureCache(tmp_path, "encA", resolution=(32, 32), camera_height=1.25)
    a = cache.get_or_compute("scene_x", [1.0, 0.0, 2.0], H0, fn)
    assert len(fn.calls) == 1 and cache.stats["misses"] == 1
    np.testing.assert_allclose(fn.calls[0][0], [1.0, 0.0, 2.0])
    a2 = cache.get_or_compute("scene_q", [1.0, 0.0, 2.0], 0.5, fn)
    assert abs(fn.calls[1][1] - math.radians(28.6)) < 1e-12 and a2 is not a  # computed at the quantized heading
    b = cache.get_or_compute("scene_x", [1.003, 0.0, 1.996], H0 + math.radians(0.04), fn)  # same cell
    assert len(fn.calls) == 2 and cache.stats["memory_hits"] == 1 and b is a
    with pytest.raises(ValueError):
        a["rgb"][0, 0] = 1.0  # cached arrays are read-only
    cache.get_or_compute("scene_x", [1.01, 0.0, 2.0], H0, fn)  # 1 cm away
    cache.get_or_compute("scene_x", [1.0, 0.0, 2.0], H0 + math.radians(0.1), fn)  # 0.1 deg away
    cache.get_or_compute("scene_y", [1.0, 0.0, 2.0], H0, fn)  # another scene
    assert len(fn.calls) == 5
    fresh = FeatureCache(tmp_path, "encA", resolution=(32, 32), camera_height=1.25)
    c = fresh.get_or_compute("scene_x", [1.0, 0.0, 2.0], H0, fn)
    assert len(fn.calls) == 5 and fresh.stats["disk_hits"] == 1
    for k in a:
        np.testing.assert_array_equal(a[k], c[k])
    for other in (FeatureCache(tmp_path, "encB", (32, 32), 1.25), FeatureCache(tmp_path, "encA", (64, 64), 1.25), FeatureCache(tmp_path, "encA", (32, 32), 0.88)):
        other.get_or_compute("scene_x", [1.0, 0.0, 2.0], H0, fn)
    assert len(fn.calls) == 8
    small = FeatureCache(tmp_path, "encA", (32, 32), 1.25, memory_items=2)
    for x in (0.0, 1.0, 2.0):
        small.get_or_compute("scene_z", [x, 0.0, 0.0], 0.0, fn)
    assert len(small._lru) == 2


def test_feature_cache_corrupt_entry_is_recomputed(tmp_path: Path) -> None:
    fn = _Counter()
    cache = FeatureCache(tmp_path, "encA", (32, 32), 1.25)
    good = {k: v.copy() for k, v in cache.get_or_compute("s", [0.0, 0.0, 0.0], 0.0, fn).items()}
    path = cache.path(cache.key("s", [0.0, 0.0, 0.0], 0.0))
    assert path.exists()
    path.write_bytes(path.read_bytes()[:50])  # truncated file
    fresh = FeatureCache(tmp_path, "encA", (32, 32), 1.25)
    out = fresh.get_or_compute("s", [0.0, 0.0, 0.0], 0.0, fn)
    assert len(fn.calls) == 2 and fresh.stats["corrupt"] == 1
    np.testing.assert_array_equal(out["rgb"], good["rgb"])
    # a readable entry whose values were changed fails its checksum
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["rgb"] = arrays["rgb"] + 1.0
    np.savez(path.with_suffix(""), **arrays)
    again = FeatureCache(tmp_path, "encA", (32, 32), 1.25)
    out = again.get_or_compute("s", [0.0, 0.0, 0.0], 0.0, fn)
    assert len(fn.calls) == 3 and again.stats["corrupt"] == 1
    np.testing.assert_array_equal(out["rgb"], good["rgb"])
    assert FeatureCache(tmp_path, "encA", (32, 32), 1.25).get_or_compute("s", [0.0, 0.0, 0.0], 0.0, fn)["rgb"].sum() == good["rgb"].sum()
    assert len(fn.calls) == 3
