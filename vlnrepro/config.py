"""Run profiles (smoke / full / paper): frozen dataclasses loaded from vlnrepro/configs/*.yaml and validated."""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(__file__).parent / "configs"
PROFILES = ("smoke", "full", "paper")


class ConfigError(ValueError):
    """A profile file has an unknown key, a missing section or a value of the wrong type."""


@dataclass(frozen=True)
class ScenesConfig:
    """How many procedural houses per split, and how large they are."""

    n_train: int = 61
    n_val_unseen: int = 11
    n_test: int = 18
    min_rooms: int = 4
    max_rooms: int = 8
    furniture_density: float = 1.0
    clutter: float = 1.0
    detail: int = 1  # tessellation of curved furniture (HouseConfig.detail)


@dataclass(frozen=True)
class EnvConfig:
    """Simulator resolution: navigability grid and render sizes."""

    navmesh_cell: float = 0.05
    rgb_res: int = 224
    depth_res: int = 256
    max_depth: float = 10.0
    hfov_deg: float = 90.0
    n_views: int = 12


@dataclass(frozen=True)
class EpisodesConfig:
    """Episode counts per split (R2R-style and RxR-style)."""

    r2r_train: int = 10819
    r2r_val_seen: int = 778
    r2r_val_unseen: int = 1839
    r2r_test: int = 3408
    rxr_train: int = 0
    rxr_val_unseen: int = 0
    instructions_per_path: int = 3


@dataclass(frozen=True)
class EncodersConfig:
    """Depth-encoder pretraining budget."""

    depth_pretrain_views: int = 20000
    depth_pretrain_epochs: int = 10
    batch_size: int = 64


@dataclass(frozen=True)
class PredictorConfig:
    """Waypoint-predictor training."""

    epochs: int = 300
    batch_size: int = 64
    lr: float = 1e-6
    max_train_nodes: int = 0  # 0 = all
    train_houses: int = 0  # houses the predictor trains on (0 = the profile's train houses; more adds predictor-only houses)
    seeds: int = 1  # training seeds per model (seed, seed + 1, ...); Table 3 reports mean and std over them
    rotation_augment: bool = False  # roll the 12 views and the target heatmap by a random multiple of 30 deg (released code)
    workers: int = 1  # processes for predictor data and training (numbers do not depend on it)


@dataclass(frozen=True)
class NetworkConfig:
    """Agent network sizes that a profile overrides (None: the network's own default, vlnrepro.agents.networks)."""

    modality_dim: int | None = None
    word_embedding_dim: int | None = None
    hidden_dim: int | None = None
    bert_cross_layers: int | None = None
    language_no_grad: bool | None = None


@dataclass(frozen=True)
class AgentTrainingConfig:
    """Imitation learning of the navigation agents."""

    epochs: int = 50
    batch_size: int = 16
    lr_cma: float = 2.5e-4
    lr_vlnbert: float = 1e-5
    max_steps: int = 20  # decisions of high-level spaces; below 20 (smoke) long spaces are capped (training.trainer.action_cap)
    max_episodes_train: int = 0  # 0 = all
    max_episodes_eval: int = 0  # 0 = all
    observations: str = "lattice"  # "lattice": nearest pose of per-house precomputed features; "exact": render + encode
    lattice_spacing: float = 0.25  # metres between lattice points (headings every 15 deg)
    # schedule sampling: probability base of executing the oracle's action (training.trainer.oracle_ratio), per dataset x agent
    ratio_r2r_cma: float = 0.75
    ratio_r2r_vlnbert: float = 0.5
    ratio_rxr_cma: float = 0.75
    ratio_rxr_vlnbert: float = 0.75
    network: NetworkConfig = field(default_factory=NetworkConfig)

    def __post_init__(self) -> None:
        """Validate the observation source."""
        if self.observations not in OBSERVATION_SOURCES:
            raise ConfigError(f"training.observations: {self.observations!r}, expected one of {OBSERVATION_SOURCES}")
        if not self.lattice_spacing > 0:
            raise ConfigError(f"training.lattice_spacing: {self.lattice_spacing!r} must be > 0")
        for name in ("ratio_r2r_cma", "ratio_r2r_vlnbert", "ratio_rxr_cma", "ratio_rxr_vlnbert"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"training.{name}: {getattr(self, name)!r} must be in [0, 1]")

    def ratio(self, dataset: str, agent: str) -> float:
        """The schedule-sampling base of a dataset's agent (ConfigError for a pair without one)."""
        name = f"ratio_{dataset}_{agent}"
        if not hasattr(self, name):
            raise ConfigError(f"training: no {name} (schedule-sampling base of the {dataset} {agent})")
        return float(getattr(self, name))


OBSERVATION_SOURCES = ("lattice", "exact")


@dataclass(frozen=True)
class Profile:
    """One complete run configuration; notebooks receive its name as a papermill parameter."""

    name: str
    description: str = ""
    seed: int = 0
    notebook_timeout_s: int = 3600
    scenes: ScenesConfig = field(default_factory=ScenesConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    episodes: EpisodesConfig = field(default_factory=EpisodesConfig)
    encoders: EncodersConfig = field(default_factory=EncodersConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    training: AgentTrainingConfig = field(default_factory=AgentTrainingConfig)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (stable key order) for hashing and logging."""
        return dataclasses.asdict(self)


def _check_type(value: Any, tp: Any, where: str) -> Any:
    """Return value if it matches the annotated type (ints accepted for floats), else raise."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            try:
                return _check_type(value, arg, where)
            except ConfigError:
                pass
        raise ConfigError(f"{where}: expected {tp}, got {type(value).__name__} {value!r}")
    if tp is type(None):
        if value is None:
            return None
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp in (int, str, bool):
        if isinstance(value, tp) and not (tp is int and isinstance(value, bool)):
            return value
    elif origin in (list, tuple):
        if isinstance(value, (list, tuple)):
            (arg, *_) = typing.get_args(tp) or (Any,)
            return tuple(_check_type(v, arg, f"{where}[{i}]") for i, v in enumerate(value))
    elif tp is Any:
        return value
    raise ConfigError(f"{where}: expected {getattr(tp, '__name__', tp)}, got {type(value).__name__} {value!r}")


def _build(cls: type, data: Any, where: str) -> Any:
    """Build dataclass cls from a mapping, rejecting unknown keys and wrong types."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(repr(k) for k in unknown)}; allowed: {sorted(names)}")
    kwargs = {}
    for key, value in data.items():
        tp = hints[key]
        sub = f"{where}.{key}"
        if dataclasses.is_dataclass(tp):
            kwargs[key] = _build(tp, value, sub)
        else:
            kwargs[key] = _check_type(value, tp, sub)
    return cls(**kwargs)


def profile_from_dict(data: dict[str, Any], source: str = "<dict>") -> Profile:
    """Validate a nested mapping into a Profile; errors name the source and the key."""
    if not isinstance(data, dict) or "name" not in data:
        raise ConfigError(f"{source}: a profile needs a top-level 'name' key")
    return _build(Profile, data, source)


def load_profile(name_or_path: str | Path) -> Profile:
    """Load a profile by name (smoke / full / paper) or from a YAML path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = CONFIG_DIR / f"{name_or_path}.yaml"
    if not path.exists():
        raise ConfigError(f"profile {name_or_path!r}: no file {path} (known: {', '.join(PROFILES)})")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    return profile_from_dict(data, str(path))
