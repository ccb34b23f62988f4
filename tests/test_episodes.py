"""R2R-CE / RxR-CE episode IO: schema validation, round trips, vocabulary, real split counts."""

from __future__ import annotations

import copy
import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from vlnrepro.data import (
    build_instruction_vocab,
    encode_instruction,
    load_episode_file,
    load_episodes,
    load_gt,
    save_episodes,
    save_gt,
)
from vlnrepro.data.episodes import tokenize
from vlnrepro.io_utils import DataError

DATA = Path("../shared/data")
R2R = DATA / "r2r_ce"
needs_data = pytest.mark.skipif(not DATA.exists(), reason="real data (../shared/data) absent")

EPISODE = {
    "episode_id": 7,
    "trajectory_id": 3,
    "scene_id": "mp3d/scanX/scanX.glb",
    "start_position": [1.0, 0.2, -3.0],
    "start_rotation": [0, 0.7071067811865476, 0, 0.7071067811865476],
    "info": {"geodesic_distance": 5.5},
    "goals": [{"position": [4.0, 0.2, 1.0], "radius": 3.0}],
    "instruction": {"instruction_text": "Walk past the sofa, then stop.", "instruction_tokens": [5, 6, 0, 0]},
    "reference_path": [[1.0, 0.2, -3.0], [2.0, 0.2, -1.0], [4.0, 0.2, 1.0]],
}


def _write_gz(path: Path, obj: object) -> Path:
    """Gzipped JSON file."""
    path.write_bytes(gzip.compress(json.dumps(obj).encode()))
    return path


def _doc(*episodes: dict) -> dict:
    """An episode document."""
    return {"episodes": list(episodes), "instruction_vocab": build_instruction_vocab(["walk past the sofa"])}


def test_load_fields(tmp_path: Path) -> None:
    eps = load_episodes(_write_gz(tmp_path / "s.json.gz", _doc(EPISODE)))
    ep = eps[0]
    assert ep.episode_id == 7 and ep.trajectory_id == 3 and ep.scan == "scanX"
    np.testing.assert_allclose(ep.start_position, [1.0, 0.2, -3.0])
    assert ep.reference_path.shape == (3, 3) and ep.geodesic_distance == 5.5
    np.testing.assert_allclose(ep.goal_position, [4.0, 0.2, 1.0])
    assert ep.instruction_tokens.tolist() == [5, 6, 0, 0]


def test_round_trip_lossless_with_extra_keys(tmp_path: Path) -> None:
    rec = copy.deepcopy(EPISODE)
    rec["instruction"].update(language="en-US", instruction_id="12")
    rec["info"]["extra_metric"] = 1.5
    rec["custom"] = {"k": [1, 2]}
    test_like = {k: v for k, v in EPISODE.items() if k not in ("goals", "info", "reference_path")}
    test_like["episode_id"] = 8
    src = _doc(rec, test_like)
    eps, vocab = load_episode_file(_write_gz(tmp_path / "in.json.gz", src))
    out = save_episodes(eps, tmp_path / "out" / "out.json.gz", vocab)
    assert json.loads(gzip.decompress(out.read_bytes())) == src
    assert eps[1].reference_path is None and eps[1].goals == ()


def test_string_episode_ids_match_gt_keys(tmp_path: Path) -> None:
    rec = dict(EPISODE, episode_id="42")
    ep = load_episodes(_write_gz(tmp_path / "e.json.gz", _doc(rec)))[0]
    gt = {"42": {"locations": [[0, 0, 0], [0.25, 0, 0]], "actions": [1, 0], "forward_steps": 1}}
    loaded = load_gt(_write_gz(tmp_path / "e_gt.json.gz", gt))
    assert ep.episode_id in loaded
    assert loaded[ep.episode_id]["locations"].shape == (2, 3)


def test_gt_round_trip(tmp_path: Path) -> None:
    gt = {5: {"locations": np.array([[0, 0, 0], [0.25, 0, 0.0]]), "actions": [1, 0], "forward_steps": 1}}
    back = load_gt(save_gt(gt, tmp_path / "g_gt.json.gz"))
    np.testing.assert_allclose(back[5]["locations"], gt[5]["locations"])
    assert back[5]["actions"].tolist() == [1, 0] and back[5]["forward_steps"] == 1


def _bad(mutate) -> dict:
    """A copy of EPISODE with one mutation."""
    rec = copy.deepcopy(EPISODE)
    mutate(rec)
    return rec


@pytest.mark.parametrize(
    "rec, field",
    [
        (_bad(lambda r: r["start_position"].pop()), "episode 7.start_position"),
        (_bad(lambda r: r.update(start_rotation=[0, 0, 0, 2])), "episode 7.start_rotation"),
        (_bad(lambda r: r.pop("scene_id")), "episode 7.scene_id"),
        (_bad(lambda r: r["goals"][0].update(position=[1, "a", 2])), "episode 7.goals[0].position"),
        (_bad(lambda r: r["goals"][0].update(radius=-1)), "episode 7.goals[0].radius"),
        (_bad(lambda r: r["info"].update(geodesic_distance="far")), "episode 7.info.geodesic_distance"),
        (_bad(lambda r: r["instruction"].pop("instruction_text")), "episode 7.instruction.instruction_text"),
        (_bad(lambda r: r["instruction"].update(instruction_tokens=[1, 2.5])), "episode 7.instruction.instruction_tokens"),
        (_bad(lambda r: r.update(reference_path=[[0, 0], [1, 1]])), "episode 7.reference_path"),
        (_bad(lambda r: r.update(reference_path=[[0, 0, float("nan")]])), "episode 7.reference_path"),
        (_bad(lambda r: r.update(episode_id=None)), "episodes[0].episode_id"),
    ],
)
def test_bad_episode_names_file_episode_field(tmp_path: Path, rec: dict, field: str) -> None:
    path = _write_gz(tmp_path / "bad.json.gz", _doc(rec))
    with pytest.raises(DataError) as err:
        load_episodes(path)
    assert err.value.field == field and err.value.path.endswith("bad.json.gz")


def test_duplicate_ids_and_bad_documents(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="duplicate"):
        load_episodes(_write_gz(tmp_path / "d.json.gz", _doc(EPISODE, EPISODE)))
    with pytest.raises(DataError, match="episodes"):
        load_episodes(_write_gz(tmp_path / "n.json.gz", {"eps": []}))
    (tmp_path / "trunc.json.gz").write_bytes(gzip.compress(b'{"episodes": [')[:-4])
    with pytest.raises(DataError, match="trunc.json.gz"):
        load_episodes(tmp_path / "trunc.json.gz")
    bad_gt = {"3": {"locations": [[0, 0]], "actions": [0], "forward_steps": 0}}
    with pytest.raises(DataError) as err:
        load_gt(_write_gz(tmp_path / "x_gt.json.gz", bad_gt))
    assert err.value.field == "episode 3.locations"


def test_tokenizer_and_vocab() -> None:
    assert tokenize("Walk past the man's sofa, then stop?") == ["walk", "past", "the", "man", "'", "s", "sofa", "then", "stop"]
    vocab = build_instruction_vocab(["walk to the sofa"])
    assert vocab["word_list"][:2] == ["<pad>", "<unk>"] and vocab["num_vocab"] == 6
    ids = encode_instruction("Walk to the bed", vocab, max_len=6)
    w = vocab["word2idx_dict"]
    assert ids.tolist() == [w["walk"], w["to"], w["the"], 1, 0, 0]


@needs_data
@pytest.mark.parametrize(
    "rel, count",
    [
        ("R2R_VLNCE_v1-2_preprocessed/train/train.json.gz", 10819),
        ("R2R_VLNCE_v1-2_preprocessed/val_seen/val_seen.json.gz", 778),
        ("R2R_VLNCE_v1-2_preprocessed/val_unseen/val_unseen.json.gz", 1839),
        ("R2R_VLNCE_v1-2_preprocessed/test/test.json.gz", 3408),
        ("R2R_VLNCE_v1-2_preprocessed_BERTidx/train/train_bertidx.json.gz", 10819),
        ("R2R_VLNCE_v1-2_preprocessed_BERTidx/val_seen/val_seen_bertidx.json.gz", 778),
        ("R2R_VLNCE_v1-2_preprocessed_BERTidx/val_unseen/val_unseen_bertidx.json.gz", 1839),
        ("R2R_VLNCE_v1-2_preprocessed_BERTidx/test/test_bertidx.json.gz", 3408),
    ],
)
def test_real_split_counts(rel: str, count: int) -> None:
    eps, vocab = load_episode_file(R2R / rel)
    assert len(eps) == count and vocab is not None
    if "test" in rel:
        assert all(e.reference_path is None and not e.goals for e in eps)
    else:
        assert all(e.reference_path is not None and e.goals for e in eps)


@needs_data
def test_real_gt_and_tokens_match_vlnce() -> None:
    base = R2R / "R2R_VLNCE_v1-2_preprocessed/val_seen"
    eps, vocab = load_episode_file(base / "val_seen.json.gz")
    gt = load_gt(base / "val_seen_gt.json.gz")
    assert set(gt) == {e.episode_id for e in eps}
    for ep in eps[:100]:
        np.testing.assert_allclose(gt[ep.episode_id]["locations"][0], ep.start_position, atol=1e-5)
        assert encode_instruction(ep.instruction_text, vocab).tolist() == ep.instruction_tokens.tolist()
