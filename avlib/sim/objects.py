"""Object catalogue: YCB objects found under the YCB root, and procedural objects (docs/method.md M8).

Mesh frames are the files' own (metres). A stable pose is applied as R = Rz(yaw) Ry(pitch) Rx(roll) about
the object's centre of mass before the object is dropped on the table and settled by physics.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from avlib.paths import assets_dir

if TYPE_CHECKING:
    import trimesh

YCB_ENV = "AVLIB_YCB_ROOT"


class ObjectError(ValueError):
    """Unknown object, missing YCB root or unreadable mesh; the message says what to do."""


@dataclass(frozen=True)
class StablePose:
    """A resting orientation: roll/pitch in rad, yaw range in deg, spawn offset of the COM above the table (m)."""

    z_offset: float
    roll: float
    pitch: float
    yaw_min: float
    yaw_max: float

    @property
    def yaw_key(self) -> str:
        """The original's yaw-table key, e.g. "0-179"."""
        return f"{int(self.yaw_min)}-{int(self.yaw_max)}"


@dataclass(frozen=True)
class ObjectSpec:
    """Everything the simulator needs to build an object."""

    id: str
    source: Literal["ycb", "procedural"]
    mesh_path: Path
    poses: tuple[StablePose, ...]
    mass: float  # kg
    com: tuple[float, float, float] | None = None  # mesh frame, m (None: computed from the mesh)
    description: str = ""
    role: str = ""  # "test", "train", ""
    part_paths: tuple[Path, ...] = field(default_factory=tuple)  # convex parts (procedural), mesh frame

    def pose(self, index: int = 0) -> StablePose:
        """Stable pose by index, with a clear error."""
        if not 0 <= index < len(self.poses):
            raise ObjectError(f"{self.id} has {len(self.poses)} stable pose(s) (indices 0..{len(self.poses) - 1}); "
                              f"got pose index {index}")
        return self.poses[index]


# 8.2 / 8.3: id -> (poses, mass kg, COM m, description)
YCB_OBJECTS: dict[str, tuple[tuple[StablePose, ...], float, tuple[float, float, float] | None, str]] = {
    "003_cracker_box": ((StablePose(0.106, 0, 0, 0, 359),), 0.411, (-0.0149, -0.0142, 0.1022), "cracker box"),
    "005_tomato_soup_can": ((StablePose(0.05, 0, 0, 0, 89),), 0.349, (-0.0093, 0.0842, 0.0500), "tomato soup can"),
    "006_mustard_bottle": ((StablePose(0.079, 0, 0, 0, 179),), 0.603, (-0.0151, -0.0231, 0.0750), "mustard bottle"),
    "008_pudding_box": ((StablePose(0.06, -1.468, 1.0788, 0, 179),), 0.187, (0.0015, 0.0188, 0.0187), "pudding box"),
    "010_potted_meat_can": ((StablePose(0.04, 0, 0, 0, 179),), 0.370, (-0.0328, -0.0264, 0.0378), "potted meat can"),
    "013_apple": ((StablePose(0.04, 0, 0, 0, 89),), 0.068, (0.0013, -0.0039, 0.0363), "apple"),
    "021_bleach_cleanser": ((StablePose(0.1, 0, 0, 0, 179),), 1.131, (-0.0171, 0.0116, 0.0997), "bleach cleanser"),
    "024_bowl": ((StablePose(0.03, 0, 0, 0, 89),), 0.147, (-0.0143, -0.0457, 0.0268), "bowl"),
    "025_mug": ((StablePose(0.03, 0, 0, 0, 89),), 0.118, (-0.0189, 0.0166, 0.0269), "mug"),
    "035_power_drill": ((StablePose(0.11, 1.596, 0.026, 0, 179),), 0.895, (-0.0307, 0.0244, 0.0236), "power drill"),
    "055_baseball": ((StablePose(0.036, 0, 0, 0, 89),), 0.148, (-0.0099, -0.0481, 0.0359), "baseball"),
    "072-a_toy_airplane": ((StablePose(0.092, 0, 0, 0, 359),), 1.09, (0.0357, 0.0308, 0.0909), "toy airplane"),
    # not in the original's objects.yaml; used in the paper's real-robot table (a ball: any yaw)
    "057_racquetball": ((StablePose(0.03, 0, 0, 0, 359),), 0.041, None, "racquetball"),
}
PAPER12: tuple[str, ...] = tuple(k for k in YCB_OBJECTS if k != "057_racquetball")
# the novel-object development set of the shared YCB root (not in the paper; its README): short can, lemon, spray
# bottle, spatula, wrench, screwdriver, clamp, foam brick
DEVSET: tuple[str, ...] = ("007_tuna_fish_can", "014_lemon", "022_windex_bottle", "033_spatula",
                           "042_adjustable_wrench", "043_phillips_screwdriver", "050_medium_clamp", "061_foam_brick")

# procedural objects: name -> (poses, role); masses come from avlib.sim.procedural
PROCEDURAL_POSES: dict[str, tuple[tuple[StablePose, ...], str]] = {
    "prism_6x6x6": ((StablePose(0.050, 0, 0, 0, 89),), "train"),
    "prism_10x8x4": ((StablePose(0.060, 1.570, 0, 0, 179), StablePose(0.070, 1.570, 1.570, 0, 179)), "train"),
    "prism_20x6x5": ((StablePose(0.040, 0, 0, 0, 179), StablePose(0.050, 1.570, 0, 0, 179),
                      StablePose(0.120, 1.570, 1.570, 0, 179)), "train"),
    "cinder_block": ((StablePose(0.015, 0, 0, 0, 89),), "train"),
    "door_handle": ((StablePose(0.015, 0, 0, 0, 359),), "train"),
    "gasket": ((StablePose(0.015, 0, 0, 0, 179),), "train"),
    "lego_2x4_stack": ((StablePose(0.02, 0, 0, 0, 179),), ""),
    "lego_l_assembly": ((StablePose(0.02, 0, 0, 0, 359),), ""),
}
TRAIN_OBJECTS: tuple[str, ...] = ("prism_6x6x6", "prism_10x8x4", "prism_20x6x5", "cinder_block", "door_handle",
                                  "gasket")
_DEFAULT_OTHER_YCB_MASS = 0.2  # kg, for YCB objects outside the paper's list


def _ycb_root_hint() -> str:
    return (f"set {YCB_ENV}=/path/to/ycb (layout <id>/google_16k/textured.obj), or put the meshes under "
            f"{assets_dir() / 'ycb'}, or download them with `python -m avlib assets fetch-ycb`")


def ycb_root(root: str | Path | None = None) -> Path | None:
    """The YCB root in use: `root`, else $AVLIB_YCB_ROOT, else <assets>/ycb if it exists, else None."""
    if root is None and os.environ.get(YCB_ENV):
        root = os.environ[YCB_ENV]
        if not Path(root).is_dir():
            raise ObjectError(f"{YCB_ENV}={root} is not a folder; {_ycb_root_hint()}, or unset {YCB_ENV} "
                              "to use the procedural objects only")
    if root is not None:
        root = Path(root)
        if not root.is_dir():
            raise ObjectError(f"YCB root {root} is not a folder; {_ycb_root_hint()}")
        return root
    default = assets_dir() / "ycb"
    return default if default.is_dir() else None


def ycb_mesh_path(root: Path, object_id: str) -> Path:
    """<root>/<id>/google_16k/textured.obj"""
    return root / object_id / "google_16k" / "textured.obj"


def ycb_ids(root: str | Path | None = None) -> list[str]:
    """YCB object ids found under the root (sorted); empty without a root."""
    r = ycb_root(root)
    if r is None:
        return []
    return sorted(p.name for p in r.iterdir() if ycb_mesh_path(r, p.name).is_file())


def procedural_ids() -> list[str]:
    """Names of the procedural objects."""
    return list(PROCEDURAL_POSES)


def available_objects(root: str | Path | None = None) -> list[str]:
    """All object ids: YCB ones under the root, then the procedural ones."""
    return ycb_ids(root) + procedural_ids()


def get_object(object_id: str, root: str | Path | None = None) -> ObjectSpec:
    """Look up an object id; unknown ids and a missing YCB root give an ObjectError saying what to do."""
    if object_id in PROCEDURAL_POSES:
        from avlib.sim import procedural

        poses, role = PROCEDURAL_POSES[object_id]
        obj = procedural.build(object_id)
        mesh = procedural.write_assets(object_id, assets_dir())
        parts = tuple(sorted(mesh.parent.glob("part_*.obj"), key=lambda p: int(p.stem.split("_")[1])))
        com = tuple(float(c) for c in obj.center_mass)
        return ObjectSpec(object_id, "procedural", mesh, poses, obj.mass, com, obj.description, role, parts)
    r = ycb_root(root)
    if r is not None and ycb_mesh_path(r, object_id).is_file():
        if object_id in YCB_OBJECTS:
            poses, mass, com, desc = YCB_OBJECTS[object_id]
            role = "test" if object_id in PAPER12 else ""
        else:
            poses, mass, com, desc, role = (novel_poses(ycb_mesh_path(r, object_id), object_id),
                                            _DEFAULT_OTHER_YCB_MASS, None, object_id, "")
        return ObjectSpec(object_id, "ycb", ycb_mesh_path(r, object_id), poses, mass, com, desc, role)
    available = available_objects(root)
    if r is None and (object_id in YCB_OBJECTS or object_id[:3].isdigit()):
        raise ObjectError(f"object {object_id!r} is a YCB object but no YCB root is set: {_ycb_root_hint()}. "
                          f"Available now: {', '.join(available)}")
    where = f" (YCB root: {r})" if r is not None else f" (no YCB root: {_ycb_root_hint()})"
    raise ObjectError(f"unknown object {object_id!r}{where}. Available: {', '.join(available)}")


def resolve_objects(spec: str, root: str | Path | None = None) -> list[str]:
    """Expand an object list: comma-separated ids, or the names paper12 / devset / train / all."""
    out: list[str] = []
    for token in (t.strip() for t in spec.split(",") if t.strip()):
        if token == "paper12":
            out += list(PAPER12)
        elif token == "devset":
            out += list(DEVSET)
        elif token == "train":
            out += list(TRAIN_OBJECTS)
        elif token == "all":
            out += available_objects(root)
        else:
            out.append(token)
    for o in out:
        get_object(o, root)  # validate early, with the clear error
    return out


_MESH_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}  # (path, mtime_ns, size) -> (vertices, faces)
_MESH_CACHE_MAX = 32


_NOVEL_POSES: dict[tuple, tuple[StablePose, ...]] = {}


def novel_poses(mesh_path: Path, object_id: str = "", min_probability: float = 0.05, max_poses: int = 4
                ) -> tuple[StablePose, ...]:
    """Resting poses of a YCB object without listed ones: as scanned first (pose 0, as before), then the resting
    poses of the mesh's convex hull about the COM `centre_of_mass` uses (trimesh.poses.compute_stable_poses),
    most probable first, with probability >= min_probability, up to max_poses in all; a pose whose up direction
    (in the mesh frame) is within 10 deg of an earlier one is left out. A COM that is not strictly inside the hull
    gives the scanned pose only. Yaw is free (0-359). Cached per process by the file's path, modification time and
    size."""
    import trimesh

    scanned = StablePose(0.0, 0, 0, 0, 359)
    path = Path(mesh_path)
    try:
        st = path.stat()
    except OSError:
        return (scanned,)
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size, min_probability, max_poses)
    if key in _NOVEL_POSES:
        return _NOVEL_POSES[key]
    spec = ObjectSpec(object_id or path.parent.parent.name, "ycb", path, (scanned,), _DEFAULT_OTHER_YCB_MASS, None,
                      "", "")
    poses, ups = [scanned], [np.array([0.0, 0.0, 1.0])]
    transforms, probs = [], []
    try:
        mesh = load_mesh(spec)
        com = centre_of_mass(spec, mesh)
        hull = mesh.convex_hull
        # a COM outside the hull (e.g. the bbox centre of an open or thin-shelled scan) rests nowhere, and trimesh's
        # search does not end on it: keep the scanned pose only
        if np.all(np.einsum("ij,ij->i", hull.face_normals, com - hull.triangles[:, 0]) < -1e-6):
            transforms, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=com, n_samples=1)
    except Exception:  # a mesh whose hull trimesh cannot analyse keeps the scanned pose only
        transforms, probs = [], []
    for T, prob in zip(transforms, probs):
        if prob < min_probability or len(poses) >= max_poses:
            break
        up = np.asarray(T, float)[2, :3]  # the mesh-frame direction that points up when resting
        if any(float(up @ u) > np.cos(np.radians(10.0)) for u in ups):
            continue
        roll, pitch = float(np.arctan2(up[1], up[2])), float(-np.arcsin(np.clip(up[0], -1.0, 1.0)))
        poses.append(StablePose(0.0, roll, pitch, 0, 359))
        ups.append(up)
    _NOVEL_POSES[key] = tuple(poses)
    return _NOVEL_POSES[key]


def load_mesh(spec: ObjectSpec) -> trimesh.Trimesh:
    """Load and validate the object's mesh (trimesh.Trimesh, mesh frame, m; geometry only: materials and
    textures are not read); clear error when corrupt.

    Each process keeps the vertices and faces of the last few meshes it loaded, keyed by path, modification
    time and size, so the study's hundreds of scenes per object read the file once; a changed file is read
    again. Every call returns a new Trimesh (callers may modify it)."""
    import trimesh

    path = Path(spec.mesh_path)
    hint = (f"re-download it with `python -m avlib assets fetch-ycb --objects {spec.id}`" if spec.source == "ycb"
            else f"delete {path.parent} so that it is regenerated")
    if not path.is_file():
        raise ObjectError(f"mesh file {path} for {spec.id} is missing; {hint}")
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    hit = _MESH_CACHE.get(key)
    if hit is not None:
        return trimesh.Trimesh(hit[0].copy(), hit[1].copy(), process=False)
    mesh = _read_mesh(path, spec, hint)
    if len(_MESH_CACHE) >= _MESH_CACHE_MAX:
        _MESH_CACHE.pop(next(iter(_MESH_CACHE)))
    _MESH_CACHE[key] = (np.array(mesh.vertices, float), np.array(mesh.faces, np.int64))
    return mesh


def _read_mesh(path: Path, spec: ObjectSpec, hint: str) -> trimesh.Trimesh:
    import trimesh

    try:
        # skip_materials: the texture images are most of the load time (JPEG decoding, deep copies) and
        # nothing here uses them; vertices and faces are the same either way (checked on the YCB meshes)
        mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    except Exception as exc:  # trimesh raises many kinds of errors on bad files
        raise ObjectError(f"mesh file {path} for {spec.id} could not be read ({type(exc).__name__}: {exc}); "
                          f"{hint}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ObjectError(f"mesh file {path} for {spec.id} holds no triangles; {hint}")
    verts = np.asarray(mesh.vertices)
    if not np.isfinite(verts).all():
        raise ObjectError(f"mesh file {path} for {spec.id} has non-finite vertices; {hint}")
    ext = verts.max(0) - verts.min(0)
    if ext.max() > 1.0 or ext.max() < 0.005:
        raise ObjectError(f"mesh file {path} for {spec.id} is {ext.max():.3g} units across; meshes must be in "
                          f"metres and between 5 mm and 1 m in size; {hint}")
    return mesh


def centre_of_mass(spec: ObjectSpec, mesh: trimesh.Trimesh) -> np.ndarray:
    """COM in the mesh frame (m): the listed one, else the volume centroid if watertight, else the bbox centre."""
    if spec.com is not None:
        return np.asarray(spec.com, float)
    if mesh.is_watertight and mesh.volume > 0:
        return np.asarray(mesh.center_mass, float)
    return np.asarray(mesh.bounds.mean(0), float)


def mesh_files(spec: ObjectSpec) -> list[Path]:
    """The files an object's geometry is read from: the mesh, then its convex parts (procedural)."""
    return [Path(spec.mesh_path), *(Path(p) for p in spec.part_paths)]


def mesh_digest(spec: ObjectSpec) -> str:
    """SHA-256 over the object's mesh files (names and bytes): equal digests, equal geometry."""
    import hashlib

    h = hashlib.sha256()
    for p in mesh_files(spec):
        h.update(p.name.encode() + b"\0")
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def open_edges(mesh: trimesh.Trimesh) -> int:
    """Edges used by one triangle only once coincident vertices are merged: 0 for a closed surface (every YCB
    google_16k mesh and every procedural mesh), > 0 when faces are missing (a hole)."""
    import trimesh

    merged = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=True)
    _, counts = np.unique(merged.edges_sorted, axis=0, return_counts=True)
    return int((counts == 1).sum())


def open_mesh_note(spec: ObjectSpec, n_open: int) -> str:
    """What a mesh with holes means for a study (one line)."""
    return (f"the mesh of {spec.id} ({spec.mesh_path}) is not closed: {n_open} open edges, faces are missing; the "
            "camera sees into it through the holes, so its inside is counted as explored and the object cloud has "
            "gaps there (grasps near the holes may be wrong); if the file is damaged, restore or re-download it")


def check_meshes(object_ids: list[str], root: str | Path | None = None) -> dict[str, dict]:
    """Load and validate every object's mesh before a run (ObjectError, naming the file, on the first broken
    one); id -> {"source", "path", "sha256", "open_edges"} (open_mesh_note says what open edges mean)."""
    out: dict[str, dict] = {}
    for oid in dict.fromkeys(object_ids):
        spec = get_object(oid, root)
        mesh = load_mesh(spec)
        out[oid] = {"source": spec.source, "path": str(spec.mesh_path), "sha256": mesh_digest(spec),
                    "open_edges": open_edges(mesh)}
    return out
