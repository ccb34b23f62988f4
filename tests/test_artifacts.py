"""Pinned artifacts (vlnrepro.artifacts): safetensors + sidecar round trip, digests, manifest, refusing overwrites; the
pinned depth encoder and predictor switches of encoders.profile / predictor.api / World.predictor on stand-ins."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnrepro import artifacts as art
from vlnrepro.io_utils import DataError


def _tensors() -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {"a.weight": torch.randn(3, 4, generator=g), "a.bias": torch.zeros(4, dtype=torch.float16),
            "steps": torch.tensor([1, 2, 3]), "scalar": torch.tensor(2.5, dtype=torch.bfloat16)}


def _pin(folder: Path, name: str = "thing", kind: str = "predictor", **extra) -> Path:
    path = folder / f"{name}.safetensors"
    art.save_artifact(path, _tensors(), {"kind": kind, "spec": {"x": (1, 2)}})
    art.update_manifest(folder, path, kind, **extra)
    return path


# ---------------------------------------------------------------- files
def test_round_trip_keeps_tensors_dtypes_and_meta(tmp_path: Path) -> None:
    path = tmp_path / "w.safetensors"
    side = art.save_artifact(path, _tensors(), {"spec": {"a": 1}, "machine": {"cpu": "x"}})
    tensors, meta = art.load_artifact(path)
    assert set(tensors) == set(_tensors()) and all(torch.equal(tensors[k], v) and tensors[k].dtype == v.dtype for k, v in _tensors().items())
    assert meta == side and meta["spec"] == {"a": 1} and meta["bytes"] == path.stat().st_size
    assert art.sidecar_path(path) == tmp_path / "w.json" and not list(tmp_path.glob("*.tmp"))


def test_tensors_digest_is_of_the_tensors_not_the_file() -> None:
    from vlnrepro.training.keys import tensors_digest

    t = _tensors()
    assert art.tensors_sha256(t) == art.tensors_sha256(dict(reversed(list(t.items()))))
    assert art.tensors_sha256(t)[:16] == tensors_digest(t)  # the digest evaluations record as `checkpoint`
    changed = dict(t, **{"a.bias": t["a.bias"].float()})
    assert art.tensors_sha256(changed) != art.tensors_sha256(t)  # dtype counts


def test_altered_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "w.safetensors"
    art.save_artifact(path, _tensors(), {})
    data = bytearray(path.read_bytes())
    data[-1] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(DataError, match=r"w\.safetensors.*sha256.*altered"):
        art.load_artifact(path)
    path.write_bytes(bytes(data) + b"x")
    with pytest.raises(DataError, match=r"w\.safetensors.*'bytes'"):
        art.load_artifact(path)


def test_forged_sidecar_digest_is_caught(tmp_path: Path) -> None:
    path = tmp_path / "w.safetensors"
    art.save_artifact(path, _tensors(), {})
    other = tmp_path / "o.safetensors"
    art.save_artifact(other, {"x": torch.ones(2)}, {})
    doc = json.loads(art.sidecar_path(path).read_text())
    doc.update({k: json.loads(art.sidecar_path(other).read_text())[k] for k in ("sha256", "bytes")})
    art.sidecar_path(path).write_text(json.dumps(doc))
    path.write_bytes(other.read_bytes())  # file and sidecar agree, the tensors digest does not
    with pytest.raises(DataError, match="tensors_sha256"):
        art.load_artifact(path)


def test_missing_file_or_sidecar_is_named(tmp_path: Path) -> None:
    path = tmp_path / "w.safetensors"
    art.save_artifact(path, _tensors(), {})
    path.unlink()
    with pytest.raises(DataError, match=r"w\.safetensors.*missing"):
        art.load_artifact(path)
    with pytest.raises(DataError, match=r"nothing\.json.*missing"):
        art.load_artifact(tmp_path / "nothing.safetensors")


def test_refuse_overwrite_unless_replace(tmp_path: Path) -> None:
    path = tmp_path / "w.safetensors"
    art.save_artifact(path, _tensors(), {"v": 1})
    with pytest.raises(art.ArtifactExists, match="replace"):
        art.save_artifact(path, {"x": torch.ones(1)}, {"v": 2})
    assert art.load_artifact(path)[1]["v"] == 1
    art.save_artifact(path, {"x": torch.ones(1)}, {"v": 2}, replace=True)
    assert art.load_artifact(path)[1]["v"] == 2
    with pytest.raises(ValueError, match="reserved"):
        art.save_artifact(tmp_path / "z.safetensors", {}, {"sha256": "x"})
    with pytest.raises(ValueError, match="safetensors"):
        art.save_artifact(tmp_path / "z.pt", {}, {})


# ---------------------------------------------------------------- manifest
def test_manifest_entries_are_updated_not_duplicated(tmp_path: Path) -> None:
    p = _pin(tmp_path)
    art.save_artifact(tmp_path / "checkpoints" / "r2r-cma-graph-s0.safetensors", _tensors(), {"kind": "checkpoint"})
    art.update_manifest(tmp_path, tmp_path / "checkpoints" / "r2r-cma-graph-s0.safetensors", "checkpoint", run_id="r2r-cma-graph-s0")
    art.save_artifact(p, {"x": torch.ones(2)}, {"kind": "predictor"}, replace=True)
    art.update_manifest(tmp_path, p, "predictor")
    entries = art.read_manifest(tmp_path)
    assert [e["name"] for e in entries] == ["checkpoints/r2r-cma-graph-s0", "thing"]
    assert entries[1]["sha256"] == art.file_sha256(p) and entries[1]["path"] == "thing.safetensors"
    assert art.find_entry(tmp_path, "checkpoint", run_id="r2r-cma-graph-s0")["path"] == "checkpoints/r2r-cma-graph-s0.safetensors"
    assert art.find_entry(tmp_path, "checkpoint", run_id="other") is None
    with pytest.raises(ValueError, match="run_id"):
        art.update_manifest(tmp_path, p, "checkpoint")
    with pytest.raises(ValueError, match="kind"):
        art.update_manifest(tmp_path, p, "weights")


def test_verify_manifest_names_missing_altered_and_unlisted_files(tmp_path: Path) -> None:
    a, b = _pin(tmp_path, "a"), _pin(tmp_path, "b")
    assert art.verify_manifest(tmp_path) == []
    data = bytearray(a.read_bytes())
    data[-1] ^= 1
    a.write_bytes(bytes(data))
    b.unlink()
    art.save_artifact(tmp_path / "c.safetensors", _tensors(), {})
    side = json.loads(art.sidecar_path(a).read_text())
    art.sidecar_path(a).write_text(json.dumps({**side, "nms": "edited"}))
    problems = art.verify_manifest(tmp_path)
    assert any("a.safetensors" in p and "altered" in p for p in problems)
    assert any("a.json" in p and "meta_sha256" in p for p in problems)
    assert any("b.safetensors" in p and "missing" in p for p in problems)
    assert any("c.safetensors" in p and "not listed" in p for p in problems)


def test_load_listed_checks_the_entry(tmp_path: Path) -> None:
    a = _pin(tmp_path, "a")
    tensors, meta = art.load_listed(tmp_path, a)
    assert torch.equal(tensors["a.weight"], _tensors()["a.weight"]) and meta["kind"] == "predictor"
    art.save_artifact(tmp_path / "u.safetensors", _tensors(), {})
    with pytest.raises(DataError, match=r"manifest\.json.*'path'.*not listed"):
        art.load_listed(tmp_path, tmp_path / "u.safetensors")
    art.save_artifact(a, {"x": torch.ones(3)}, {"kind": "predictor"}, replace=True)  # consistent file + sidecar, not the pinned one
    with pytest.raises(DataError, match=r"a\.safetensors.*(sha256|bytes)"):
        art.load_listed(tmp_path, a)


def test_malformed_manifest_names_entry_and_field(tmp_path: Path) -> None:
    art.manifest_path(tmp_path).write_text(json.dumps([{"name": "x", "kind": "checkpoint", "path": "x.safetensors", "sha256": "", "bytes": 1}]))
    with pytest.raises(DataError, match=r"\[0\]\.run_id"):
        art.read_manifest(tmp_path)
    art.manifest_path(tmp_path).write_text(json.dumps([{"name": "x", "kind": "predictor", "path": "../x.safetensors", "sha256": "", "bytes": 1}]))
    with pytest.raises(DataError, match=r"\[0\]\.path"):
        art.read_manifest(tmp_path)


# ---------------------------------------------------------------- pinned depth encoder
TINY_DEPTH = dict(widths=(8, 8, 8, 8), feature_dim=16, n_directions=4)


def _fake_pinned_encoder(profile, cache: Path, seed: int, spec_seed: int | None = None) -> tuple[Path, object]:
    """A random tiny depth encoder pinned under the profile's spec (of spec_seed), as pin_depth_encoder writes it."""
    from vlnrepro.encoders.depth import DepthEncoderConfig, config_to_dict, make_depth_encoder
    from vlnrepro.encoders.profile import pinned_depth_encoder_path, profile_depth_spec

    model = make_depth_encoder(DepthEncoderConfig(input_size=16, **TINY_DEPTH), seed)
    out = pinned_depth_encoder_path(cache)
    art.save_artifact(out, model.state_dict(), {"kind": "depth-encoder", "spec": profile_depth_spec(profile, seed if spec_seed is None else spec_seed),
                                                "spec_hash": "test", "config": config_to_dict(model.config)})
    art.update_manifest(out.parent, out, "depth-encoder")
    return out, model


def test_pinned_depth_encoder_is_used_when_its_spec_is_the_profiles(tmp_path: Path, monkeypatch) -> None:
    from vlnrepro.config import load_profile
    from vlnrepro.encoders import depth_pretrain
    from vlnrepro.encoders.features import PanoramaEncoder
    from vlnrepro.encoders.profile import pinned_depth_encoder
    from vlnrepro.encoders.rgb import state_dict_digest

    profile, cache = load_profile("smoke"), tmp_path / "smoke" / "cache"
    monkeypatch.setattr(depth_pretrain, "pretrain_depth_encoder", lambda *a, **k: pytest.fail("must not pretrain"))
    assert pinned_depth_encoder(profile, cache, 0) is None  # nothing pinned
    out, model = _fake_pinned_encoder(profile, cache, 0)
    depth = pinned_depth_encoder(profile, cache, 0)
    assert depth is not None and not depth.training and not any(p.requires_grad for p in depth.parameters())
    assert state_dict_digest(depth) == state_dict_digest(model)
    x = np.random.default_rng(0).uniform(0, 5, (2, 32, 32)).astype(np.float32)
    assert torch.equal(depth(x), model.eval()(x))
    assert pinned_depth_encoder(profile, cache, 1) is None  # another seed: another spec, pretrain instead
    assert pinned_depth_encoder(replace(profile, encoders=replace(profile.encoders, depth_pretrain_epochs=9)), cache, 0) is None
    rgb = torch.nn.Identity()
    rgb.version, rgb.feature_dim = "rgb", 3
    assert PanoramaEncoder(rgb, depth).version == PanoramaEncoder(rgb, model).version  # equal weights: equal encoder version
    data = bytearray(out.read_bytes())
    data[-1] ^= 1
    out.write_bytes(bytes(data))
    with pytest.raises(DataError, match="depth_encoder.safetensors"):
        pinned_depth_encoder(profile, cache, 0)


def test_profile_encoder_falls_back_to_pretraining_and_pin_refuses_overwrite(tmp_path: Path, monkeypatch) -> None:
    from vlnrepro.config import load_profile
    from vlnrepro.encoders import depth_pretrain, profile as prof
    from vlnrepro.encoders.depth import make_depth_encoder, weights_payload, DepthEncoderConfig
    from vlnrepro.io_utils import atomic_save_torch

    profile, cache = load_profile("smoke"), tmp_path / "smoke" / "cache"
    calls = []

    def fake_pretrain(profile, scene_ids, out_path, seed, **kw):
        calls.append(seed)
        spec = depth_pretrain.pretrain_spec(profile, scene_ids, seed)
        atomic_save_torch(out_path, weights_payload(make_depth_encoder(DepthEncoderConfig(input_size=16, **TINY_DEPTH), seed + 5)))
        return {"complete": True, "spec": spec, "spec_hash": depth_pretrain._digest(spec), "steps": 1}

    monkeypatch.setattr(depth_pretrain, "pretrain_depth_encoder", fake_pretrain)
    monkeypatch.setattr("vlnrepro.encoders.pretrain_depth_encoder", fake_pretrain)
    monkeypatch.setattr("vlnrepro.encoders.RGBEncoder", lambda: _StubRGB())
    _fake_pinned_encoder(profile, cache, 0, spec_seed=3)  # pinned for another seed's spec
    enc = prof.profile_encoder(profile, cache, 0)
    assert calls == [0] and enc.depth.config.feature_dim == 16  # pretrained (here: faked) into the cache
    with pytest.raises(art.ArtifactExists, match="depth_encoder"):
        prof.pin_depth_encoder(profile, cache, 0)
    assert calls == [0]  # refused before any training
    out = prof.pin_depth_encoder(profile, cache, 0, machine={"cpu": "test"}, replace=True)
    meta = art.read_sidecar(out)
    assert meta["machine"] == {"cpu": "test"} and art.same_spec(meta["spec"], prof.profile_depth_spec(profile, 0))
    assert art.verify_manifest(out.parent) == []
    pinned = prof.profile_encoder(profile, cache, 0)
    assert calls == [0, 0] and pinned.version == enc.version  # the pinned copy of the cached weights: same version


class _StubRGB(torch.nn.Module):
    """A stand-in for the ImageNet RGB encoder (no weights to load)."""

    version, feature_dim = "stub", 3


# ---------------------------------------------------------------- pinned predictor
def _export(folder: Path, seed: int = 0):
    """A tiny random Transformer predictor exported to folder (NMS threshold 0.25 + seed), as notebook 03 exports."""
    from vlnrepro.predictor.api import export_predictor
    from vlnrepro.predictor.models import PredictorModelConfig, build_model
    from vlnrepro.predictor.nms import NMSConfig

    cfg = PredictorModelConfig(rgb_dim=6, depth_dim=4, proj_dim=8, hidden=8, n_layers=1, n_heads=2, ff_dim=16, mlp_hidden=8)
    torch.manual_seed(seed)
    model = build_model("transformer", cfg)
    export_predictor(folder, model, "transformer", cfg, NMSConfig(threshold=0.25 + seed), {"seed": seed})
    return model


def _features(n: int = 2) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"rgb": rng.normal(size=(n, 12, 6)).astype(np.float32), "depth": rng.normal(size=(n, 12, 4)).astype(np.float32)}


def test_pinned_predictor_switch_and_its_digest(tmp_path: Path) -> None:
    from vlnrepro.config import load_profile
    from vlnrepro.predictor import api
    from vlnrepro.training.provenance import predictor_digest

    profile, cache = load_profile("smoke"), tmp_path / "smoke" / "cache"
    _export(cache / "predictor", seed=0)
    exported = api.load_agent_predictor(cache, api.predictor_spec(profile))  # nothing pinned: the cache's export
    assert exported.cfg.threshold == 0.25
    out = api.pin_predictor(cache / "predictor", api.pinned_predictor_path(cache), api.predictor_spec(profile), {"cpu": "test"})
    assert out == tmp_path / "smoke" / "artifacts" / "predictor.safetensors" and art.verify_manifest(out.parent) == []
    _export(cache / "predictor", seed=1)  # the cache's export changes; the pinned one is what the agents get
    pinned = api.load_agent_predictor(cache, api.predictor_spec(profile))
    assert pinned.cfg == exported.cfg and predictor_digest(pinned) == predictor_digest(exported)
    assert art.read_sidecar(out)["weights_digest"] == predictor_digest(exported)
    assert np.array_equal(pinned.heatmaps(_features()), exported.heatmaps(_features()))
    other = replace(profile, predictor=replace(profile.predictor, epochs=profile.predictor.epochs + 1))
    assert api.load_agent_predictor(cache, api.predictor_spec(other)).cfg.threshold == 1.25  # not made for it: the cache's
    workers = replace(profile, predictor=replace(profile.predictor, workers=7))
    assert api.load_agent_predictor(cache, api.predictor_spec(workers)).cfg.threshold == 0.25  # workers: same predictor
    assert api.agent_predictor_exists(cache) and api.agent_predictor_exists(tmp_path / "none" / "cache") is False
    with pytest.raises(art.ArtifactExists):
        api.pin_predictor(cache / "predictor", out, api.predictor_spec(profile))


def test_world_predictor_loads_the_pinned_predictor(tmp_path: Path) -> None:
    from vlnrepro.config import load_profile
    from vlnrepro.predictor import api
    from vlnrepro.training.provenance import predictor_digest
    from vlnrepro.training.world import World

    profile, cache = load_profile("smoke"), tmp_path / "smoke" / "cache"
    model = _export(tmp_path / "elsewhere", seed=0)
    api.pin_predictor(tmp_path / "elsewhere", api.pinned_predictor_path(cache), api.predictor_spec(profile))
    world = World(profile, cache)  # no export in its cache: only the pinned artifact
    p = world.predictor()
    assert predictor_digest(p) == predictor_digest(api.WaypointPredictor(model)) and p.predictor.cfg.threshold == 0.25
    path = api.pinned_predictor_path(cache)
    data = bytearray(path.read_bytes())
    data[-1] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(DataError, match="predictor.safetensors"):
        World(profile, cache).predictor()
