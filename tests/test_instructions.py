"""Instruction grammar (turns, rooms, landmarks, stop place, determinism) and tokenization (word vocab, WordPiece)."""

from __future__ import annotations

import gzip
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from vlnrepro.data.episodes import tokenize
from vlnrepro.data.instructions import (
    OBJECT_NAMES,
    ROOM_NAMES,
    InstructionConfig,
    generate_instructions,
    path_facts,
    word_count,
)
from vlnrepro.data.tokenize import (
    BERT_MAX_LEN,
    WORD_MAX_LEN,
    bert_decode,
    bert_token_ids,
    build_word_vocab,
    decode_words,
    encode_words,
    load_bert_tokenizer,
)
from vlnrepro.scenes import generate_house
from vlnrepro.scenes.furniture import CATEGORIES
from vlnrepro.scenes.house import HouseConfig
from vlnrepro.scenes.palette import NAMED_COLORS
from vlnrepro.scenes.primitives import box_room

DATA = Path("../shared/data")
BERT_DIR = DATA / "r2r_ce" / "R2R_VLNCE_v1-2_preprocessed_BERTidx"


def _empty_room(types: str = "room") -> dict:
    """Metadata of a 10 x 10 m room without objects or doors."""
    return {"rooms": [{"id": 0, "type": types, "polygon": [[0, 0], [10, 0], [10, 10], [0, 10]]}], "doors": [], "objects": []}


def _path(*xz: tuple[float, float]) -> np.ndarray:
    """Floor-level path through (x, z) points."""
    return np.array([[x, 0.0, z] for x, z in xz])


# ---------------------------------------------------------------- turns


# facing -z (heading 0), walking -z then +x is a RIGHT turn (clockwise seen from above); -z then -x is LEFT.
@pytest.mark.parametrize("end_x, side, other", [(9.0, "right", "left"), (1.0, "left", "right")])
def test_l_shaped_path_turn_direction(end_x: float, side: str, other: str) -> None:
    path = _path((5, 9), (5, 5), (5, 1), (end_x, 1))
    facts = path_facts(path, _empty_room(), start_heading=0.0)
    assert [leg.turn for leg in facts.legs] == ["straight", side]
    assert facts.legs[1].turn_deg == pytest.approx(90.0 if side == "left" else -90.0)
    for seed in range(12):
        for text in generate_instructions(path, _empty_room(), seed, 3, "r2r", start_heading=0.0):
            words = set(re.findall(r"[a-z]+", text.lower()))
            assert side in words and other not in words, text
    for text in generate_instructions(path, _empty_room(), 0, 3, "rxr", start_heading=0.0):
        words = set(re.findall(r"[a-z]+", text.lower()))
        assert side in words and other not in words, text


def test_start_heading_names_first_turn() -> None:
    path = _path((5, 9), (5, 5), (5, 1))  # walking -z (heading 0)
    assert path_facts(path, _empty_room(), start_heading=math.pi).legs[0].turn == "around"
    assert path_facts(path, _empty_room(), start_heading=-math.pi / 2).legs[0].turn == "left"  # facing +x
    assert path_facts(path, _empty_room(), start_heading=math.pi / 2).legs[0].turn == "right"  # facing -x
    assert path_facts(path, _empty_room(), start_heading=math.radians(40)).legs[0].turn == "slight right"
    assert path_facts(path, _empty_room(), start_heading=None).legs[0].turn == "none"


def test_short_zigzag_folds_into_one_turn() -> None:
    # right 90 then after 0.5 m right 90 again: one "around" (net 180 degrees)
    path = _path((5, 9), (5, 5), (5.5, 5), (5.5, 8))
    facts = path_facts(path, _empty_room(), start_heading=0.0, config=InstructionConfig(min_leg=1.0))
    assert [leg.turn for leg in facts.legs] == ["straight", "around"]


# ---------------------------------------------------------------- rooms, landmarks, stop place


def _house_path(seed: int):
    """A generated house and a path: room centre -> its door -> along the hallway -> another door -> room centre."""
    scene = generate_house(seed, HouseConfig(min_rooms=4, max_rooms=6))
    meta = scene.metadata
    rooms = {r["id"]: r for r in meta["rooms"]}
    centre = {i: np.asarray(r["polygon"], float).mean(axis=0) for i, r in rooms.items()}
    hall_doors = [d for d in meta["doors"] if 0 in d["rooms"]]
    d1, d2 = hall_doors[0], hall_doors[-1]
    a, b = (next(r for r in d["rooms"] if r != 0) for d in (d1, d2))

    def beside(door: dict, room: int) -> tuple[float, float]:
        c = np.asarray(door["center"], float)[[0, 2]]
        v = centre[room] - c
        v = np.array([v[0], 0.0]) if door["axis"] == "z" else np.array([0.0, v[1]])
        p = c + 0.6 * v / np.linalg.norm(v)
        return float(p[0]), float(p[1])

    path = _path(tuple(centre[a]), beside(d1, a), beside(d1, 0), beside(d2, 0), beside(d2, b), tuple(centre[b]))
    return meta, path, rooms[a]["type"], rooms[b]["type"]


def _mentions(text: str) -> tuple[list[tuple[str, str | None]], set[str]]:
    """(category, colour or None) object mentions and room types mentioned in a text."""
    text = text.lower()
    obj_names = sorted(((name, cat) for cat in CATEGORIES for name in OBJECT_NAMES.get(cat, (cat,))), key=lambda x: -len(x[0]))
    colors = "|".join(sorted(NAMED_COLORS, key=len, reverse=True))
    objects = []
    for name, cat in obj_names:
        for m in re.finditer(rf"(?:\b({colors}) )?\b{re.escape(name)}\b", text):
            objects.append((cat, m.group(1)))
        text = re.sub(rf"\b{re.escape(name)}\b", " ", text)
    rooms = set()
    for rtype, names in ROOM_NAMES.items():
        for name in sorted(names, key=len, reverse=True):
            if re.search(rf"\b{re.escape(name)}\b", text):
                rooms.add(rtype)
            text = re.sub(rf"\b{re.escape(name)}\b", " ", text)
    return objects, rooms


def _footprint_distance(obj: dict, path: np.ndarray) -> float:
    """Distance (x-z) from an object's footprint to a densely sampled path."""
    pts = np.concatenate([np.linspace(a, b, 50) for a, b in zip(path[:-1, [0, 2]], path[1:, [0, 2]])])
    lo, hi = np.asarray(obj["bbox_min"])[[0, 2]], np.asarray(obj["bbox_max"])[[0, 2]]
    return float(np.linalg.norm(np.maximum(np.maximum(lo - pts, pts - hi), 0), axis=1).min())


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_mentions_are_on_or_near_the_path(seed: int) -> None:
    meta, path, start_type, goal_type = _house_path(seed)
    facts = path_facts(path, meta, start_heading=0.3)
    visited = {v.room_type for v in facts.rooms}
    assert {start_type, goal_type, "hallway"} <= visited
    near = {(o["category"], o["color_name"]) for o in meta["objects"] if _footprint_distance(o, path) <= 1.5 + 1e-6}
    assert {(lm.category, lm.color) for lm in facts.landmarks} <= near
    if facts.stop.kind == "object":
        goal = facts.stop.landmark
        obj = next(o for o in meta["objects"] if o["id"] == goal.object_id)
        assert _footprint_distance(obj, np.stack([path[-1], path[-1]])) <= 1.2 + 1e-6
    n_landmark_mentions = 0
    for style in ("r2r", "rxr"):
        for text in generate_instructions(path, meta, seed, 3, style, start_heading=0.3):
            objects, rooms = _mentions(text)
            assert rooms <= visited, (rooms, visited, text)
            for cat, color in objects:
                ok = [c for c, col in near if c == cat and (color is None or col == color)]
                assert ok, (cat, color, text)
            n_landmark_mentions += len(objects)
            assert goal_type in rooms or facts.stop.kind == "object", text
    assert n_landmark_mentions > 0


def test_stop_place_kinds() -> None:
    meta = _empty_room("kitchen")
    meta["objects"] = [{"id": 7, "category": "fridge", "color_name": "white", "room_id": 0,
                        "bbox_min": [5.3, 0, 0.5], "bbox_max": [6.0, 1.8, 1.2]}]
    path = _path((5, 9), (5, 5), (5, 1))
    facts = path_facts(path, meta, 0.0)
    assert facts.stop.kind == "object" and facts.stop.landmark.category == "fridge"
    assert facts.landmarks[0].side == "right"  # +x of a walker facing -z
    texts = generate_instructions(path, meta, 0, 3, "r2r", 0.0)
    assert all("fridge" in t or "refrigerator" in t for t in texts)
    meta["objects"] = []
    meta["doors"] = [{"id": 0, "rooms": [0, 1], "center": [5.0, 0.0, 0.6], "width": 1.0, "axis": "x"}]
    meta["rooms"].append({"id": 1, "type": "bathroom", "polygon": [[0, -3], [10, -3], [10, 0], [0, 0]]})
    facts = path_facts(path, meta, 0.0)
    assert facts.stop.kind == "door" and facts.stop.door_room_type == "bathroom"
    meta["doors"] = []
    assert path_facts(path, meta, 0.0).stop.kind == "room"


# ---------------------------------------------------------------- determinism and lengths


def test_determinism_and_variety() -> None:
    meta, path, _, _ = _house_path(4)
    a = generate_instructions(path, meta, 11, 3, "r2r", 1.0)
    assert a == generate_instructions(path, meta, 11, 3, "r2r", 1.0)
    assert len(set(a)) == 3  # three different instructions per path
    assert a != generate_instructions(path, meta, 12, 3, "r2r", 1.0)
    assert generate_instructions(path, meta, 11, 3, "rxr", 1.0) == generate_instructions(path, meta, 11, 3, "rxr", 1.0)


def test_styles_lengths() -> None:
    r2r, rxr = [], []
    for seed in (1, 2, 3, 4, 5):
        meta, path, _, _ = _house_path(seed)
        r2r += [word_count(t) for t in generate_instructions(path, meta, seed, 3, "r2r", 0.5)]
        rxr += [word_count(t) for t in generate_instructions(path, meta, seed, 3, "rxr", 0.5)]
    assert 15 <= np.mean(r2r) <= 45, r2r
    assert 70 <= np.mean(rxr) <= 160, rxr
    assert np.mean(rxr) > 2 * np.mean(r2r)


def test_box_room_obstacles_are_landmarks() -> None:
    scene = box_room(6.0, 6.0, obstacles=[((3.5, 0, 2.5), (4.5, 1.0, 3.5))])
    path = _path((3, 5.5), (3, 3), (3, 0.5))
    facts = path_facts(path, scene.metadata, 0.0)
    assert [lm.category for lm in facts.landmarks] == ["box"] and facts.landmarks[0].side == "right"


def test_bad_path_raises() -> None:
    with pytest.raises(ValueError):
        path_facts(np.zeros((1, 3)), _empty_room())
    with pytest.raises(ValueError):
        path_facts(np.zeros((3, 3)), _empty_room())


# ---------------------------------------------------------------- word vocabulary


def test_word_vocab_round_trip() -> None:
    texts = ["Walk out of the bedroom and turn left.", "Stop next to the red sofa, then wait."]
    vocab = build_word_vocab(texts)
    assert vocab["word_list"][:2] == ["<pad>", "<unk>"] and vocab["PAD_INDEX"] == 0 and vocab["UNK_INDEX"] == 1
    assert vocab["num_vocab"] == len(vocab["word_list"]) == len(vocab["itos"]) == len(vocab["stoi"])
    assert vocab["word_list"][2:] == sorted(vocab["word_list"][2:])
    for text in texts:
        ids = encode_words(text, vocab)
        assert ids.shape == (WORD_MAX_LEN,) and ids[-1] == 0
        assert decode_words(ids, vocab) == tokenize(text)
    unk = encode_words("walk into the kitchen", vocab)
    assert unk[1] == 1 and unk[3] == 1 and decode_words(unk, vocab) == ["walk", "<unk>", "the", "<unk>"]


@pytest.mark.skipif(not DATA.exists(), reason="needs ../shared/data")
def test_word_vocab_schema_matches_r2r_ce() -> None:
    with gzip.open(DATA / "r2r_ce/R2R_VLNCE_v1-2_preprocessed/val_seen/val_seen.json.gz") as fh:
        doc = json.load(fh)
    real = doc["instruction_vocab"]
    ours = build_word_vocab(e["instruction"]["instruction_text"] for e in doc["episodes"])
    assert set(ours) == set(real)
    assert ours["word_list"][:2] == real["word_list"][:2] and (ours["PAD_INDEX"], ours["UNK_INDEX"]) == (real["PAD_INDEX"], real["UNK_INDEX"])
    ep = doc["episodes"][0]
    assert len(ep["instruction"]["instruction_tokens"]) == WORD_MAX_LEN
    assert np.array_equal(encode_words(ep["instruction"]["instruction_text"], real), ep["instruction"]["instruction_tokens"])


# ---------------------------------------------------------------- WordPiece


def test_bert_ids_shape_and_truncation() -> None:
    tok = load_bert_tokenizer()
    ids = bert_token_ids("Walk past the red sofa.", tok)
    assert ids.shape == (BERT_MAX_LEN,) and ids[0] == 101 and 102 in ids and ids[-1] == 0
    assert bert_decode(ids, tok) == "walk past the red sofa."
    long = bert_token_ids(" ".join(["left"] * 200), tok)
    assert long.shape == (BERT_MAX_LEN,) and long[-1] == 102 and (long != 0).all()


@pytest.mark.skipif(not BERT_DIR.exists(), reason="needs ../shared/data")
def test_bert_ids_match_r2r_ce_bertidx() -> None:
    tok = load_bert_tokenizer()
    with gzip.open(BERT_DIR / "val_unseen/val_unseen_bertidx.json.gz") as fh:
        episodes = json.load(fh)["episodes"]
    n_long = 0
    for ep in episodes:
        ref = ep["instruction"]["instruction_tokens"]
        ours = bert_token_ids(ep["instruction"]["instruction_text"], tok, len(ref))
        assert ours.tolist() == ref, ep["episode_id"]
        n_long += ref[-1] != 0
    assert n_long > 0  # the check covered truncated instructions too
