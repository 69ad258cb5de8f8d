"""What ``regolith check`` says about a shaped ground: the surface built and checked as a
run builds it (maps and meshes read, boulders placed, the lander placed over it), so a bad
map or mesh, or a footprint off the map, is the same one-line ConfigError before a run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .placement import lander_model_for_case, placement_for_case
from .surface import TerrainSurface, surface_for_case, terrain_surface

__all__ = ["shaped_ground_text"]


def _describe(surf: TerrainSurface) -> list[str]:
    lines = []
    if surf.heights is not None:
        b = surf.bounds()
        h = surf.heights
        lines.append(f"#   height field {h.shape[0]} x {h.shape[1]} nodes at {surf.spacing[0]:g} x {surf.spacing[1]:g} m, "
                     f"x {b[0]:g}..{b[1]:g} m, y {b[2]:g}..{b[3]:g} m, heights {h.min():.4g}..{h.max():.4g} m")
    else:
        lines.append("#   the plane z = 0")
    for k, b in enumerate(surf.bodies):
        what = "sphere" if surf.meshes[k] is None else "mesh"
        c = b.centre
        lines.append(f"#   boulder {k}: {what}, centre ({c[0]:.4g}, {c[1]:.4g}, {c[2]:.4g}) m, radius {b.radius:.4g} m")
    for k, f in zip(surf.free_index, surf.free):
        c = f.centre
        what = "mesh" if f.is_mesh else "sphere"
        lines.append(f"#   boulder {k}: free {what} (rigid ground only), centre of mass ({c[0]:.4g}, {c[1]:.4g}, "
                     f"{c[2]:.4g}) m, radius {f.radius:.4g} m, {f.mass:.4g} kg")
    return lines


def shaped_ground_text(kind: str, model: Any, path: str | Path) -> str:
    """TOML comment lines on the shaped ground of a terrain or case file ("" without one)."""
    if kind == "terrain":
        surf = terrain_surface(model, source=str(path), allow_free=True) if model.has_surface else None
        lines = []
    elif kind == "case":
        surf, _, tpath = surface_for_case(model)
        if surf is None:
            return ""
        pl = placement_for_case(model, lander_model_for_case(model))  # the footprint on the map
        t = model.touchdown
        lines = [f"#   lander axis at ({t.position_x:g}, {t.position_y:g}) m, released "
                 f"{t.gap:g} m above the surface (terrain file {tpath})",
                 f"#   ground normals under the pads: " + ", ".join(
                     f"({n[0]:.3f}, {n[1]:.3f}, {n[2]:.3f})" for n in pl.pad_normals)]
    else:
        return ""
    if surf is None:
        return ""
    return "\n# shaped ground:\n" + "\n".join(_describe(surf) + lines) + "\n"
