"""Profiles load, validate and reject bad keys / types with a message naming the key."""

import dataclasses

import pytest

from vlnrepro.config import PROFILES, ConfigError, load_profile, profile_from_dict


@pytest.mark.parametrize("name", PROFILES)
def test_profiles_load_and_are_frozen(name):
    p = load_profile(name)
    assert p.name == name
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.seed = 3  # type: ignore[misc]


def test_paper_profile_uses_paper_resolutions_and_budget():
    p = load_profile("paper")
    assert (p.env.rgb_res, p.env.depth_res) == (224, 256)
    assert p.training.epochs == 50 and p.training.batch_size == 16
    assert (p.scenes.n_train, p.scenes.n_val_unseen, p.scenes.n_test) == (61, 11, 18)


def test_unknown_key_is_named():
    with pytest.raises(ConfigError, match="scenes.*'n_trian'"):
        profile_from_dict({"name": "x", "scenes": {"n_trian": 3}}, "x.yaml")


def test_wrong_type_is_named():
    with pytest.raises(ConfigError, match=r"x.yaml.env.rgb_res"):
        profile_from_dict({"name": "x", "env": {"rgb_res": "big"}}, "x.yaml")
    with pytest.raises(ConfigError, match="seed"):
        profile_from_dict({"name": "x", "seed": True}, "x.yaml")


def test_int_accepted_for_float_and_missing_profile_named(tmp_path):
    p = profile_from_dict({"name": "x", "env": {"max_depth": 5}})
    assert p.env.max_depth == 5.0 and isinstance(p.env.max_depth, float)
    with pytest.raises(ConfigError, match="nosuch"):
        load_profile("nosuch")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_profile(bad)
