"""Scenes: procedural houses (trimesh), mesh/material IO, room/object metadata."""

from vlnrepro.scenes.benchmark import SPLIT_SIZES, benchmark_scene_ids, get_scene, scene_seed
from vlnrepro.scenes.house import GENERATOR_VERSION, HouseConfig, generate_house
from vlnrepro.scenes.io import export_glb, load_scene, save_scene, scene_hash
from vlnrepro.scenes.primitives import box_room
from vlnrepro.scenes.scene import Material, Scene

__all__ = [
    "GENERATOR_VERSION",
    "SPLIT_SIZES",
    "HouseConfig",
    "Material",
    "Scene",
    "benchmark_scene_ids",
    "box_room",
    "export_glb",
    "generate_house",
    "get_scene",
    "load_scene",
    "save_scene",
    "scene_hash",
    "scene_seed",
]
