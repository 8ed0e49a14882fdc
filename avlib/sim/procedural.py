"""Procedural (non-YCB) objects built with trimesh from convex parts.

Every object is a set of watertight convex parts, so a physics engine can use an exact compound
collision shape (one convex hull per part); `ProceduralObject.mesh` is the merged render mesh.

Mesh frame: metres, z up, the axis-aligned bounding box of the merged mesh centred at the origin.
Every object rests stably on a horizontal table in this frame (roll = pitch = 0); only its yaw is free.
Parts touch but do not overlap, so the sum of the part volumes is the object volume and the
uniform-density centre of mass (`ProceduralObject.center_mass`) is exact.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import trimesh

from avlib.files import write_if_changed

#: Bump when the geometry of any builder changes (recorded in each asset folder's manifest.json).
ASSET_VERSION = "procedural-1"

_CYLINDER_SECTIONS = 48  # rosette and neck of the door handle
_STUD_SECTIONS = 24  # Lego studs


@dataclass(frozen=True)
class ProceduralObject:
    """A rigid object made of convex parts (mesh frame, metres) with its total mass (kg).

    The builders return fresh meshes on every call; treat the parts as read-only.
    """

    name: str
    parts: tuple[trimesh.Trimesh, ...]
    mass: float
    description: str

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("ProceduralObject needs a non-empty name")
        if not self.parts:
            raise ValueError(f"ProceduralObject {self.name!r} needs at least one convex part")
        if not self.mass > 0.0:
            raise ValueError(f"ProceduralObject {self.name!r}: mass must be > 0 kg, got {self.mass}")
        for k, part in enumerate(self.parts):
            if not (part.is_watertight and part.is_convex):
                raise ValueError(
                    f"ProceduralObject {self.name!r}: part {k} is not a watertight convex mesh "
                    f"(watertight={part.is_watertight}, convex={part.is_convex}); split it into convex pieces"
                )

    @property
    def mesh(self) -> trimesh.Trimesh:
        """Concatenation of the parts (render mesh; internal faces where parts touch). A new copy per call."""
        return trimesh.util.concatenate([p.copy() for p in self.parts])

    @property
    def volume(self) -> float:
        """Total volume (m^3): the sum of the (non-overlapping) part volumes."""
        return float(sum(p.volume for p in self.parts))

    @property
    def center_mass(self) -> np.ndarray:
        """Centre of mass (m, mesh frame) for a uniform density."""
        vols = np.array([p.volume for p in self.parts])
        coms = np.array([p.center_mass for p in self.parts])
        return (vols[:, None] * coms).sum(axis=0) / vols.sum()

    @property
    def extents(self) -> np.ndarray:
        """Bounding-box size (m) along the mesh-frame x, y, z axes."""
        lo, hi = _bounds(self.parts)
        return hi - lo


# ----------------------------------------------------------------------------------------------
# geometry helpers (all in metres)


def _box(size: Sequence[float], centre: Sequence[float] = (0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Axis-aligned box of `size` (x, y, z) centred at `centre`."""
    return trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix(centre))


def _box_span(lo: Sequence[float], hi: Sequence[float]) -> trimesh.Trimesh:
    """Axis-aligned box with corners `lo` and `hi`."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return _box(hi_a - lo_a, (lo_a + hi_a) / 2.0)


def _cylinder(radius: float, length: float, centre: Sequence[float], axis: str, sections: int) -> trimesh.Trimesh:
    """Cylinder (a convex prism with `sections` sides) along the x, y or z axis, centred at `centre`."""
    rot = {
        "z": np.eye(4),
        "x": trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]),
        "y": trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]),
    }[axis]
    tf = trimesh.transformations.translation_matrix(centre) @ rot
    return trimesh.creation.cylinder(radius=radius, height=length, sections=sections, transform=tf)


def _bounds(parts: Sequence[trimesh.Trimesh]) -> tuple[np.ndarray, np.ndarray]:
    verts = np.vstack([p.vertices for p in parts])
    return verts.min(axis=0), verts.max(axis=0)


def _centred(parts: Sequence[trimesh.Trimesh]) -> tuple[trimesh.Trimesh, ...]:
    """Translate all parts together so the bounding box of their union is centred at the origin."""
    lo, hi = _bounds(parts)
    shift = -(lo + hi) / 2.0
    out = []
    for p in parts:
        q = p.copy()
        q.apply_translation(shift)
        out.append(q)
    return tuple(out)


def _rotation_taking(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """4x4 homogeneous rotation taking unit vector `a` onto unit vector `b` (smallest angle)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        if np.dot(a, b) > 0:
            return np.eye(4)
        raise ValueError("antiparallel vectors: rotation axis undefined")
    angle = np.arctan2(s, np.dot(a, b))
    return trimesh.transformations.rotation_matrix(angle, axis / s)


def _rest_on_facet(parts: Sequence[trimesh.Trimesh], down_hint: Sequence[float]) -> tuple[trimesh.Trimesh, ...]:
    """Rotate the parts so that they rest on the statically stable hull facet whose outward normal is closest
    to `down_hint`; that facet becomes horizontal at the bottom (normal -z), by the smallest rotation."""
    hull = trimesh.convex.convex_hull(np.vstack([p.vertices for p in parts]))
    vols = np.array([p.volume for p in parts])
    com = (vols[:, None] * np.array([p.center_mass for p in parts])).sum(axis=0) / vols.sum()
    transforms, _ = trimesh.poses.compute_stable_poses(hull, center_mass=com)
    down = np.array([0.0, 0.0, -1.0])
    # each stable transform puts its facet on z = 0: the facet normal (construction frame) is R^T (0, 0, -1)
    normals = np.array([t[:3, :3].T @ down for t in transforms])
    hint = np.asarray(down_hint, float) / np.linalg.norm(down_hint)
    best = normals[int(np.argmax(normals @ hint))]
    if float(best @ hint) < 0.95:
        raise RuntimeError(f"no stable facet near {down_hint}; fix the construction (closest normal {best})")
    rot = _rotation_taking(best, down)
    out = []
    for p in parts:
        q = p.copy()
        q.apply_transform(rot)
        out.append(q)
    return tuple(out)


# ----------------------------------------------------------------------------------------------
# builders


def _prism(name: str, size: tuple[float, float, float], mass: float) -> ProceduralObject:
    cm = "x".join(f"{s * 100:g}" for s in size)
    return ProceduralObject(
        name=name,
        parts=(_box(size),),
        mass=mass,
        description=f"Prism {cm} (solid box {size[0]} x {size[1]} x {size[2]} m, origin at the box centre)",
    )


def build_prism_6x6x6() -> ProceduralObject:
    """Solid box 0.06 x 0.06 x 0.06 m, 0.8856 kg (original prismAV6x6x6)."""
    return _prism("prism_6x6x6", (0.06, 0.06, 0.06), 0.8856)


def build_prism_10x8x4() -> ProceduralObject:
    """Solid box 0.10 x 0.08 x 0.04 m (x, y, z), 1.312 kg (original prismAV10x8x4)."""
    return _prism("prism_10x8x4", (0.10, 0.08, 0.04), 1.312)


def build_prism_20x6x5() -> ProceduralObject:
    """Solid box 0.20 x 0.06 x 0.05 m (x, y, z), 2.46 kg (original prismAV20x6x5)."""
    return _prism("prism_20x6x5", (0.20, 0.06, 0.05), 2.46)


def build_door_handle() -> ProceduralObject:
    """Lever door handle lying on its side, 0.3 kg.

    Parts: rosette (cylinder 0.055 m diameter, 0.010 m thick), neck (cylinder 0.020 m diameter, 0.050 m long,
    coaxial with the rosette), lever bar (0.120 m long, 0.015 m along the neck axis, 0.020 m tall) across the
    neck end, reaching 0.015 m to one side of the neck axis and 0.105 m to the other.
    How it lies: the rosette stands on its rim, the neck points roughly along +x and the lever bar runs along +y;
    the object rests on the rosette rim and on the outer lower long edge of the lever bar, so the neck axis is
    tilted about 15 deg (rising towards the rosette). Overall about 0.082 x 0.133 x 0.056 m.
    """
    r_ros, t_ros = 0.0275, 0.010
    r_neck, l_neck = 0.010, 0.050
    bar_len, bar_t, bar_h, bar_back = 0.120, 0.015, 0.020, 0.015
    x_neck0 = t_ros
    x_bar0 = t_ros + l_neck
    parts = [
        _cylinder(r_ros, t_ros, (t_ros / 2, 0.0, 0.0), "x", _CYLINDER_SECTIONS),
        _cylinder(r_neck, l_neck, (x_neck0 + l_neck / 2, 0.0, 0.0), "x", _CYLINDER_SECTIONS),
        _box_span((x_bar0, -bar_back, -bar_h / 2), (x_bar0 + bar_t, bar_len - bar_back, bar_h / 2)),
    ]
    # support line (xz section) from the rosette's inner lower rim to the bar's outer lower edge
    dx, dz = x_bar0 + bar_t - t_ros, r_ros - bar_h / 2
    hint = np.array([dz, 0.0, -dx])
    return ProceduralObject(
        name="door_handle",
        parts=_centred(_rest_on_facet(parts, hint)),
        mass=0.3,
        description="Lever door handle (rosette, neck, lever bar) lying on its side",
    )


def build_gasket(segments: int = 16) -> ProceduralObject:
    """Flat ring, outer diameter 0.080 m, inner 0.050 m, 0.015 m thick, lying flat (axis z), 0.05 kg.

    Built from `segments` convex wedge blocks (hull of the segment's 8 corners), so the outer and inner
    boundaries are regular polygons inscribed in the circles (corners at multiples of 360/segments deg from +x).
    """
    if segments < 3:
        raise ValueError(f"gasket needs at least 3 segments, got {segments}")
    r_in, r_out, thick = 0.025, 0.040, 0.015
    angles = np.linspace(0.0, 2 * np.pi, segments + 1)
    parts = []
    for a0, a1 in zip(angles[:-1], angles[1:]):
        pts = [
            (r * np.cos(a), r * np.sin(a), z)
            for r in (r_in, r_out)
            for a in (a0, a1)
            for z in (-thick / 2, thick / 2)
        ]
        parts.append(trimesh.convex.convex_hull(np.array(pts)))
    return ProceduralObject(
        name="gasket",
        parts=_centred(parts),
        mass=0.05,
        description=f"Gasket: flat ring 80/50 mm diameter, 15 mm thick ({segments} convex segments)",
    )


#: Cinder block dimensions (m): outer length (x), width (y), height (z), wall thickness.
CINDER_BLOCK_SIZE = (0.435, 0.203, 0.203)
CINDER_BLOCK_WALL = 0.034


def build_cinder_block() -> ProceduralObject:
    """Cinder block 0.435 x 0.203 x 0.203 m (x, y, z) with 0.034 m walls and two vertical cores, 5 kg.

    Parts: two long side walls (full length, at y = +-(0.203 - 0.034)/2) and three cross webs between them
    (both ends and the middle). Each core is 0.1665 x 0.135 m, open at the top and bottom.
    """
    lx, ly, lz = CINDER_BLOCK_SIZE
    w = CINDER_BLOCK_WALL
    parts = [
        _box((lx, w, lz), (0.0, -(ly - w) / 2, 0.0)),
        _box((lx, w, lz), (0.0, (ly - w) / 2, 0.0)),
    ]
    inner_y = ly - 2 * w
    for xc in (-(lx - w) / 2, 0.0, (lx - w) / 2):
        parts.append(_box((w, inner_y, lz), (xc, 0.0, 0.0)))
    return ProceduralObject(
        name="cinder_block",
        parts=_centred(parts),
        mass=5.0,
        description="Cinder block 435 x 203 x 203 mm, 34 mm walls, two hollow cores",
    )


#: Lego-like brick unit (m): stud pitch, brick body height, stud diameter, stud height.
LEGO_PITCH = 0.024
LEGO_HEIGHT = 0.019
LEGO_STUD_DIAMETER = 0.010
LEGO_STUD_HEIGHT = 0.009


def _brick(nx: int, ny: int, at: tuple[int, int], level: int, covered: set[tuple[int, int]]) -> list[trimesh.Trimesh]:
    """A solid nx x ny brick body with its near corner at stud cell `at` (grid units), on layer `level`,
    plus one cylindrical stud per cell that is not in `covered` (cells hidden under a brick above)."""
    i0, j0 = at
    z0 = level * LEGO_HEIGHT
    parts = [
        _box_span(
            (i0 * LEGO_PITCH, j0 * LEGO_PITCH, z0),
            ((i0 + nx) * LEGO_PITCH, (j0 + ny) * LEGO_PITCH, z0 + LEGO_HEIGHT),
        )
    ]
    for i in range(i0, i0 + nx):
        for j in range(j0, j0 + ny):
            if (i, j) in covered:
                continue
            centre = ((i + 0.5) * LEGO_PITCH, (j + 0.5) * LEGO_PITCH, z0 + LEGO_HEIGHT + LEGO_STUD_HEIGHT / 2)
            parts.append(_cylinder(LEGO_STUD_DIAMETER / 2, LEGO_STUD_HEIGHT, centre, "z", _STUD_SECTIONS))
    return parts


def _cells(nx: int, ny: int, at: tuple[int, int]) -> set[tuple[int, int]]:
    return {(i, j) for i in range(at[0], at[0] + nx) for j in range(at[1], at[1] + ny)}


def build_lego_2x4_stack() -> ProceduralObject:
    """Two 2x4 Lego-like bricks (long side along x), the top one shifted by two studs along +x, 0.2 kg.

    Brick unit: pitch 0.024 m, body height 0.019 m, studs 0.010 m diameter x 0.009 m. Studs hidden under
    the top brick are omitted. Rests on the bottom brick; 0.144 x 0.048 x 0.047 m overall.
    """
    top_at = (2, 0)
    parts = _brick(4, 2, (0, 0), 0, covered=_cells(4, 2, top_at)) + _brick(4, 2, top_at, 1, covered=set())
    return ProceduralObject(
        name="lego_2x4_stack",
        parts=_centred(parts),
        mass=0.2,
        description="Two stacked 2x4 Lego-like bricks offset by two studs",
    )


def build_lego_l_assembly() -> ProceduralObject:
    """L-shaped assembly of three Lego-like bricks, 0.25 kg (same brick unit as lego_2x4_stack).

    Bottom layer: a 2x4 brick along x (cells x 0-3, y 0-1) and a 2x2 brick beside its first two columns
    (cells x 0-1, y 2-3), together an L; top layer: a 2x4 brick along y over cells x 0-1, y 0-3, bridging
    both. Footprint 0.096 x 0.096 m (an L), height 0.047 m; rests on both bottom bricks.
    """
    top_at = (0, 0)
    cover = _cells(2, 4, top_at)
    parts = (
        _brick(4, 2, (0, 0), 0, covered=cover)
        + _brick(2, 2, (0, 2), 0, covered=cover)
        + _brick(2, 4, top_at, 1, covered=set())
    )
    return ProceduralObject(
        name="lego_l_assembly",
        parts=_centred(parts),
        mass=0.25,
        description="L-shaped assembly of three Lego-like bricks (2x4, 2x2 below; 2x4 on top)",
    )


BUILDERS: dict[str, Callable[[], ProceduralObject]] = {
    "prism_6x6x6": build_prism_6x6x6,
    "prism_10x8x4": build_prism_10x8x4,
    "prism_20x6x5": build_prism_20x6x5,
    "door_handle": build_door_handle,
    "gasket": build_gasket,
    "cinder_block": build_cinder_block,
    "lego_2x4_stack": build_lego_2x4_stack,
    "lego_l_assembly": build_lego_l_assembly,
}


def build(name: str) -> ProceduralObject:
    """Build the procedural object `name` (deterministic; fresh meshes each call)."""
    try:
        builder = BUILDERS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown procedural object {name!r}; available: {', '.join(sorted(BUILDERS))}"
        ) from None
    return builder()


# ----------------------------------------------------------------------------------------------
# assets on disk


def _obj_bytes(mesh: trimesh.Trimesh) -> bytes:
    text = trimesh.exchange.obj.export_obj(
        mesh, include_normals=False, include_color=False, include_texture=False, write_texture=False,
        digits=10, header=None,
    )
    return text.encode("utf-8")


def write_assets(name: str, assets_dir: Path) -> Path:
    """Write `<assets_dir>/procedural/<name>/mesh.obj` (merged mesh), `part_<k>.obj` per convex part and
    `manifest.json` (version, mass, sha256 of each file); return the path of mesh.obj.

    OBJ coordinates are metres in the mesh frame. Files whose content is already identical are not rewritten
    (their mtime is kept), stale `part_<k>.obj` files are removed; writes are atomic, so concurrent callers
    are safe.
    """
    obj = build(name)
    folder = Path(assets_dir) / "procedural" / name
    folder.mkdir(parents=True, exist_ok=True)
    files = {"mesh.obj": _obj_bytes(obj.mesh)}
    files.update({f"part_{k}.obj": _obj_bytes(p) for k, p in enumerate(obj.parts)})
    manifest = {
        "version": ASSET_VERSION,
        "name": obj.name,
        "mass_kg": obj.mass,
        "n_parts": len(obj.parts),
        "units": "m",
        "sha256": {fname: hashlib.sha256(data).hexdigest() for fname, data in files.items()},
    }
    for fname, data in files.items():
        write_if_changed(folder / fname, data)
    for stale in folder.glob("part_*.obj"):
        if stale.name not in files:
            stale.unlink(missing_ok=True)
    write_if_changed(folder / "manifest.json", (json.dumps(manifest, indent=1, sort_keys=True) + "\n").encode())
    return folder / "mesh.obj"
