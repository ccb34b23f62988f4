"""Scenes: procedural houses (trimesh), mesh/material IO, room/object metadata."""

from vlnrepro.scenes.scene import Material, Scene

__all__ = ["Material", "Scene"]
