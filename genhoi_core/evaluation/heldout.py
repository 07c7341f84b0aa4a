"""The developers' held-out set: objects and prompts that are in none of the splits.

The splits measure how well the models learned the procedural generator; a user
brings *their own* mesh file and *their own* words. This set stands in for them:

* meshes built from trimesh primitives the object library never makes (capsule,
  cone, hexagonal prism, disk, L-shaped block, wedge) and pybullet_data meshes
  the cross-dataset split never uses (bunny, soccer ball, cube, mug and
  ``random_urdfs`` 500-999, which the split excludes), each scaled to a largest
  extent in 0.2-0.8 m and written to an OBJ/STL file the way a user would;
* prompts for every interaction type the generator knows, phrased with verbs and
  nouns of our own, not taken from the generator's text templates.

:func:`heldout_items` pairs them deterministically (every object meets several
interaction types, every type several objects).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from genhoi_core.errors import GenHOIError

EXTENT_RANGE_M = (0.2, 0.8)  # largest extent of a held-out object
# Prompt per interaction type, ``{noun}`` filled with the object's noun.
PROMPTS = {
    "lift_put_down": "pick up the {noun} and set it back down",
    "lift_carry": "grab the {noun} and carry it a few steps forward",
    "push": "shove the {noun} across the floor",
    "pull": "drag the {noun} back towards yourself",
    "pick_place": "move the {noun} over to the side",
    "rotate": "spin the {noun} around on the spot",
    "lift_overhead": "hoist the {noun} up above your head",
    "carry_one_hand": "walk off holding the {noun} in just one hand",
    "drag_one_hand": "pull the {noun} along the floor behind you with one hand",
    "kick": "kick the {noun} across the room",
}
# Prompts of the types the cycled set above leaves out (kept out of random draws, so of the
# built splits too): evaluated one type at a time, every held-out object with it (``interaction``).
EXTRA_PROMPTS = {
    "tip_over": "push the {noun} over so it falls onto its side",
    "place_at_height": "set the {noun} up on top of the cabinet",
}
_RANDOM_URDFS = (517, 603, 688, 742, 811, 905)  # >= 500: never in the cross-dataset split


@dataclass(frozen=True)
class HeldOutObject:
    name: str
    noun: str
    path: Path  # the mesh file, as a user would pass it


@dataclass(frozen=True)
class HeldOutItem:
    obj: HeldOutObject
    interaction: str
    text: str


def _primitives():
    import trimesh

    l_block = trimesh.util.concatenate([trimesh.creation.box((0.5, 0.2, 0.2)),
                                        trimesh.creation.box((0.2, 0.2, 0.3)).apply_translation((-0.15, 0, 0.25))])
    wedge = trimesh.Trimesh(vertices=[[0, 0, 0], [0.5, 0, 0], [0, 0.35, 0], [0.5, 0.35, 0], [0, 0, 0.3], [0, 0.35, 0.3]],
                            faces=[[0, 2, 1], [1, 2, 3], [0, 1, 4], [2, 5, 3], [0, 4, 2], [2, 4, 5], [1, 3, 4],
                                   [3, 5, 4]])
    return {
        "capsule": ("capsule", trimesh.creation.capsule(height=0.35, radius=0.1).apply_transform(
            trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])), 0.55),
        "cone": ("cone", trimesh.creation.cone(radius=0.18, height=0.4), 0.4),
        "hex_prism": ("crate", trimesh.creation.cylinder(radius=0.2, height=0.3, sections=6), 0.45),
        "disk": ("disk", trimesh.creation.cylinder(radius=0.3, height=0.06, sections=32), 0.6),
        "l_block": ("block", l_block, 0.5),
        "wedge": ("wedge", wedge, 0.45),
    }


def _pybullet_meshes():
    import pybullet_data
    import trimesh

    root = Path(pybullet_data.getDataPath())
    out = {"bunny": ("bunny", root / "bunny.obj", 0.35), "soccerball": ("ball", root / "soccerball.obj", 0.25),
           "cube": ("cube", root / "cube.obj", 0.3), "mug": ("mug", root / "objects" / "mug.obj", 0.2)}
    for i, index in enumerate(_RANDOM_URDFS):
        extent = EXTENT_RANGE_M[0] + (EXTENT_RANGE_M[1] - EXTENT_RANGE_M[0]) * (i + 0.5) / len(_RANDOM_URDFS)
        out[f"random_{index}"] = ("object", root / "random_urdfs" / f"{index:03d}" / f"{index:03d}.obj", extent)
    meshes = {}
    for name, (noun, path, extent) in out.items():
        loaded = trimesh.load(path, force="mesh", process=True)
        meshes[name] = (noun, loaded, extent)
    return meshes


def heldout_objects(directory: str | os.PathLike) -> list[HeldOutObject]:
    """Write the held-out meshes into ``directory`` (z up, metres) and list them."""
    import trimesh

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    objects = []
    for name, (noun, mesh, extent) in {**_primitives(), **_pybullet_meshes()}.items():
        mesh = mesh.copy()
        mesh.apply_scale(extent / float(np.max(mesh.extents)))
        mesh.apply_translation(-mesh.bounds.mean(axis=0))
        if not mesh.is_watertight:
            trimesh.repair.fill_holes(mesh)
        suffix = ".stl" if len(objects) % 2 else ".obj"  # both formats, as users bring them
        path = directory / f"{name}{suffix}"
        if not path.exists():
            mesh.export(path)
        objects.append(HeldOutObject(name=name, noun=noun, path=path))
    return objects


def heldout_items(directory: str | os.PathLike, *, per_object: int = 3, interaction: str | None = None
                  ) -> list[HeldOutItem]:
    """Each object with ``per_object`` interaction types, cycling so every type meets many objects; or,
    with ``interaction``, each object once with that type's prompt."""
    prompts = {**PROMPTS, **EXTRA_PROMPTS}
    if interaction is not None:
        if interaction not in prompts:
            raise GenHOIError(f"no held-out prompt for {interaction!r}; valid: {', '.join(prompts)}")
        return [HeldOutItem(obj=obj, interaction=interaction, text=prompts[interaction].format(noun=obj.noun))
                for obj in heldout_objects(directory)]
    kinds = list(PROMPTS)
    items = []
    for i, obj in enumerate(heldout_objects(directory)):
        for j in range(per_object):
            kind = kinds[(i * per_object + j) % len(kinds)]
            items.append(HeldOutItem(obj=obj, interaction=kind, text=PROMPTS[kind].format(noun=obj.noun)))
    return items
