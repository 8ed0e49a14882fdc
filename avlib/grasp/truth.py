"""A grasp against the simulation's ground truth: does any collision box of the gripper hold part of the true
object surface? (docs/method.md M3.11)

The synthesiser only sees the fused cloud and the unexplored lattice; under depth noise or from few views a grasp
can be accepted whose finger or palm box cuts through the real object. Here the true mesh (world frame) is sampled
uniformly on its surface and the samples deeper than `tol` inside each box are counted. The default tolerance is
half a voxel's diagonal (0.0075 m voxels: 6.5 mm): the cloud the synthesiser checks is a voxel grid, so a box edge
may graze the surface by that much without being wrong.
"""
from __future__ import annotations

import numpy as np

from avlib.grasp.synthesis import Grasp, GraspConfig, points_in_gripper


def grasp_from_json(d: dict) -> Grasp:
    """A Grasp from its `to_json` dict (as stored in an episode row's `grasp` column)."""
    try:
        return Grasp(contacts=np.asarray(d["contacts"], float), width=float(d["width"]), quality=float(d["quality"]),
                     approach_pitch_deg=float(d["approach_pitch_deg"]), hand_pose=np.asarray(d["hand_pose"], float),
                     centre=np.asarray(d["centre"], float), n_candidates=int(d.get("n_candidates", 0)),
                     rank=int(d.get("rank", 0)), axis_lift=float(d.get("axis_lift", 0.0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not a stored grasp ({exc}); expected the dict of Grasp.to_json()") from None


def surface_samples(vertices: np.ndarray, faces: np.ndarray, world_from_object: np.ndarray, n: int = 20000,
                    seed: int = 0) -> np.ndarray:
    """(n, 3) points spread uniformly (by area) over the mesh surface, in the world frame (m)."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
    if mesh.area <= 0:
        raise ValueError("the mesh has no surface area; check that its faces index its vertices")
    pts, _ = trimesh.sample.sample_surface(mesh, int(n), seed=seed)
    T = np.asarray(world_from_object, float)
    return np.asarray(pts, float) @ T[:3, :3].T + T[:3, 3]


def default_tolerance(config: GraspConfig | None = None) -> float:
    """Half a voxel's diagonal (m)."""
    return (config or GraspConfig()).voxel * float(np.sqrt(3.0)) / 2.0


def box_intrusions(grasp: Grasp, samples: np.ndarray, tol: float | None = None,
                   config: GraspConfig | None = None) -> dict[str, int]:
    """Surface samples (world, m) deeper than `tol` (m) inside each gripper box (fingers, palm, camera and the two
    axis-check boxes): {box name: count}."""
    tol = default_tolerance(config) if tol is None else float(tol)
    return points_in_gripper(grasp, samples, config, include_basic=True, shrink=tol)


def collides_with_truth(grasp: Grasp, samples: np.ndarray, tol: float | None = None,
                        config: GraspConfig | None = None) -> bool:
    """True if any gripper box holds a true-surface sample deeper than `tol`."""
    return any(box_intrusions(grasp, samples, tol, config).values())


def _raycaster(vertices: np.ndarray, faces: np.ndarray, world_from_object: np.ndarray):
    """An open3d RaycastingScene of the mesh placed in the world frame."""
    import open3d as o3d

    T = np.asarray(world_from_object, float)
    V = np.asarray(vertices, float) @ T[:3, :3].T + T[:3, 3]
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(np.asarray(faces, np.uint32)))
    return rs


def signed_distance(vertices: np.ndarray, faces: np.ndarray, world_from_object: np.ndarray, points: np.ndarray
                    ) -> np.ndarray:
    """Signed distance (m, negative inside) of world points (N,3; m) to the true mesh placed in the world frame."""
    import open3d as o3d

    pts = np.asarray(points, np.float32).reshape(-1, 3)
    rs = _raycaster(vertices, faces, world_from_object)
    return rs.compute_signed_distance(o3d.core.Tensor(pts)).numpy().astype(float)


def true_normals(vertices: np.ndarray, faces: np.ndarray, world_from_object: np.ndarray, points: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(unit face normals, distances in m) of the true mesh (world frame) at the surface points nearest `points`
    (world, m)."""
    import open3d as o3d

    rs = _raycaster(vertices, faces, world_from_object)
    pts = np.asarray(points, float).reshape(-1, 3)
    q = rs.compute_closest_points(o3d.core.Tensor(pts.astype(np.float32)))
    n = q["primitive_normals"].numpy().astype(float)
    d = np.linalg.norm(q["points"].numpy() - pts, axis=1)
    return n / np.linalg.norm(n, axis=1, keepdims=True), d


def true_quality(vertices: np.ndarray, faces: np.ndarray, world_from_object: np.ndarray, contacts: np.ndarray
                 ) -> float:
    """The antipodal quality 180 - (A + B) (deg) of two contacts (world, m) with the true mesh normals at the
    nearest surface points (normal sign ignored, as in synthesis)."""
    c = np.asarray(contacts, float).reshape(2, 3)
    n, _ = true_normals(vertices, faces, world_from_object, c)
    return _quality(c, n)


def _quality(contacts: np.ndarray, normals: np.ndarray) -> float:
    """180 - (A + B) (deg): A, B = angles between the contact axis and either normal, sign ignored."""
    axis = (contacts[0] - contacts[1]) / np.linalg.norm(contacts[0] - contacts[1])
    a, b = (np.degrees(np.arccos(min(1.0, abs(float(axis @ v))))) for v in normals)
    return 180.0 - (a + b)


def closing_quality(vertices: np.ndarray, faces: np.ndarray, world_from_object: np.ndarray, contacts: np.ndarray,
                    reach: float = 0.02) -> float:
    """The antipodal quality 180 - (A + B) (deg) where the fingers really touch: each finger closes along the
    closing axis from `reach` (m) outside its contact (world, m) and the true face normal is taken where that line
    first meets the mesh (normal sign ignored). NaN if a line misses the mesh before passing the other contact.
    Unlike true_quality (nearest surface points) this is right for contacts inside a thin part's outline."""
    import open3d as o3d

    c = np.asarray(contacts, float).reshape(2, 3)
    axis = (c[0] - c[1]) / np.linalg.norm(c[0] - c[1])
    span = float(np.linalg.norm(c[0] - c[1])) + reach
    rays = np.array([[*(c[0] + reach * axis), *(-axis)], [*(c[1] - reach * axis), *axis]], np.float32)
    hit = _raycaster(vertices, faces, world_from_object).cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    if not np.all(t <= span):
        return float("nan")
    n = hit["primitive_normals"].numpy().astype(float)
    return _quality(c, n / np.linalg.norm(n, axis=1, keepdims=True))
