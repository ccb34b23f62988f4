"""Top-down map of a scene (rooms coloured by type, doors, object boxes) with matplotlib."""

from __future__ import annotations

from typing import Any

import numpy as np

ROOM_COLORS: dict[str, str] = {
    "hallway": "#d9d9d9", "living room": "#f4c27a", "kitchen": "#9fd5a3", "bathroom": "#9cc9ec", "bedroom": "#d7b3e6",
    "dining room": "#f2a7a0", "office": "#c9c27a", "laundry room": "#b7e0dc", "room": "#eeeeee",
}


def draw_topdown(scene: Any, ax: Any, show_objects: bool = True, show_doors: bool = True, labels: bool = True) -> Any:
    """Draw the scene's metadata (x right, z down as seen from above) on a matplotlib axis; returns ax."""
    from matplotlib.patches import Polygon, Rectangle

    meta = scene.metadata
    for room in meta.get("rooms", []):
        poly = np.asarray(room["polygon"], float)
        ax.add_patch(Polygon(poly, closed=True, facecolor=ROOM_COLORS.get(room["type"], "#eeeeee"), edgecolor="black", lw=1.5))
        if labels:
            c = poly.mean(0)
            ax.text(c[0], c[1], f"{room['type']}\n#{room['id']}", ha="center", va="center", fontsize=8, weight="bold", alpha=0.7)
    if show_objects:
        for obj in meta.get("objects", []):
            lo, hi = obj["bbox_min"], obj["bbox_max"]
            face = tuple(obj.get("color", (0.5, 0.5, 0.5)))
            ax.add_patch(Rectangle((lo[0], lo[2]), hi[0] - lo[0], hi[2] - lo[2], facecolor=face, edgecolor="black", lw=0.5,
                                   alpha=0.35 if not obj.get("blocks", True) else 0.85, zorder=2 + (obj.get("on_object") is not None)))
            if labels and obj.get("on_object") is None and obj.get("blocks", True):
                ax.text((lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2, obj["category"], ha="center", va="center", fontsize=5, zorder=4)
    if show_doors:
        for door in meta.get("doors", []):
            x, _, z = door["center"]
            half = door["width"] / 2
            xs, zs = ([x - half, x + half], [z, z]) if door["axis"] == "x" else ([x, x], [z - half, z + half])
            ax.plot(xs, zs, color="red", lw=3, solid_capstyle="butt", zorder=5)
    if not meta.get("rooms"):
        v = np.asarray(scene.mesh.vertices)
        ax.scatter(v[:, 0], v[:, 2], s=0.2, c="gray")
    ax.set_aspect("equal")
    ax.autoscale_view()
    if not ax.yaxis_inverted():
        ax.invert_yaxis()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(scene.scene_id)
    return ax
