"""Scenes: procedural houses (trimesh), mesh/material IO, room/object metadata."""

from vlnrepro.scenes.benchmark import (
    BENCHMARK_ID_RE, BENCHMARK_PREFIX, SPLIT_SIZES, benchmark_house, benchmark_scene_ids, declared_scene_ids, is_benchmark_id,
    scene_seed,
)
from vlnrepro.scenes.house import GENERATOR_VERSION, HouseConfig, generate_house
from vlnrepro.scenes.io import export_glb, load_scene, save_scene, scene_hash
from vlnrepro.scenes.primitives import box_room
from vlnrepro.scenes.resolve import SceneRef, SceneResolver, get_scene
from vlnrepro.scenes.scene import Material, Scene

__all__ = [
    "BENCHMARK_ID_RE",
    "BENCHMARK_PREFIX",
    "GENERATOR_VERSION",
    "SPLIT_SIZES",
    "HouseConfig",
    "Material",
    "Scene",
    "SceneRef",
    "SceneResolver",
    "benchmark_house",
    "benchmark_scene_ids",
    "box_room",
    "declared_scene_ids",
    "export_glb",
    "generate_house",
    "get_scene",
    "is_benchmark_id",
    "load_scene",
    "save_scene",
    "scene_hash",
    "scene_seed",
]
