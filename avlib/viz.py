"""Visualisation helpers.

Rerun part: write a recording (.rrd) of an active-vision episode (camera poses, depth images, fused object
cloud, unexplored lattice points, optional gripper boxes) and summarise a recording read back from disk.
Rerun is imported lazily inside the functions, so ``import avlib.viz`` does not require ``rerun-sdk``.

Frames: world is z-up right-handed, metres. Camera frame is RDF (x right, y down, z forward). Poses are
world-from-frame 4x4 homogeneous matrices. Intrinsics K have pixel centres at integer coordinates (which is
also the convention of rerun's depth-cloud back-projection).
"""
from __future__ import annotations

import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

if TYPE_CHECKING:
    from rerun import RecordingStream

# ----------------------------------------------------------------------------------------------------------
# Rerun recordings
# ----------------------------------------------------------------------------------------------------------

VIEW_TIMELINE = "view"  # sequence timeline, one step per captured view

# Colours (RGB uint8) and point radii (m) used in recordings.
OBJECT_COLOR = (230, 120, 30)
UNEXPLORED_COLOR = (70, 130, 220)
TABLE_COLOR = (150, 150, 150)
CAMERA_PATH_COLOR = (240, 220, 40)
BOX_COLOR = (40, 200, 90)
OBJECT_RADIUS = 0.002
UNEXPLORED_RADIUS = 0.001
TABLE_RADIUS = 0.001
CAMERA_PATH_RADIUS = 0.002


@dataclass
class RrdView:
    """One captured view and the fused state after it."""

    label: str  # e.g. "view 0 (az 180.0, polar 25.7)"
    camera_pose: np.ndarray  # (4,4) world-from-camera; camera axes x right, y down, z forward (RDF)
    K: np.ndarray  # (3,3) intrinsics, pixel centres at integer coordinates
    width: int
    height: int
    depth: np.ndarray  # (H,W) metres along the optical axis (z-depth), NaN = no return
    object_points: np.ndarray  # (N,3) world m: fused object cloud after this view
    unexplored_points: np.ndarray  # (M,3) world m: unexplored lattice points after this view


@dataclass
class RrdBox:
    """An oriented box (e.g. one gripper finger / palm box of a grasp)."""

    label: str
    pose: np.ndarray  # (4,4) world-from-box-frame
    min_corner: np.ndarray  # (3,) in the box frame, m
    max_corner: np.ndarray  # (3,) in the box frame, m


def _check_points(name: str, pts: Any) -> np.ndarray:
    a = np.asarray(pts, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values")
    return a


def _check_pose(name: str, pose: Any) -> np.ndarray:
    T = np.asarray(pose, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) homogeneous matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} contains non-finite values")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"{name} last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) <= 0:
        raise ValueError(f"{name} rotation block is not a proper rotation (orthonormal, det +1)")
    return T


_CheckedView = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # pose, K, depth, object, unexplored
_CheckedBox = tuple[np.ndarray, np.ndarray, np.ndarray]  # pose, min corner, max corner


def _check_view(i: int, v: RrdView) -> _CheckedView:
    """Validate one view; return (pose, K, depth float32 with no-data = 0, object pts, unexplored pts)."""
    name = f"views[{i}]"
    pose = _check_pose(f"{name}.camera_pose", v.camera_pose)
    K = np.asarray(v.K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"{name}.K must have shape (3, 3), got {K.shape}")
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"{name}.K must be finite with positive focal lengths")
    for attr in ("width", "height"):
        val = getattr(v, attr)
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val <= 0:
            raise ValueError(f"{name}.{attr} must be a positive int, got {val!r}")
    depth = np.asarray(v.depth)
    if depth.ndim != 2 or depth.shape != (v.height, v.width):
        raise ValueError(
            f"{name}.depth must be 2-D with shape (height, width) = ({v.height}, {v.width}), got {depth.shape}"
        )
    if not np.issubdtype(depth.dtype, np.number) or np.issubdtype(depth.dtype, np.complexfloating):
        raise ValueError(f"{name}.depth must be a real numeric array, got dtype {depth.dtype}")
    depth = depth.astype(np.float32)  # copy; rerun treats 0 as "no data"
    depth[~np.isfinite(depth)] = 0.0
    obj = _check_points(f"{name}.object_points", v.object_points)
    unx = _check_points(f"{name}.unexplored_points", v.unexplored_points)
    return pose, K, depth, obj, unx


def _check_box(i: int, b: RrdBox) -> _CheckedBox:
    name = f"boxes[{i}]"
    if not isinstance(b.label, str) or not b.label:
        raise ValueError(f"{name}.label must be a non-empty str, got {b.label!r}")
    pose = _check_pose(f"{name}.pose", b.pose)
    lo = np.asarray(b.min_corner, dtype=np.float64)
    hi = np.asarray(b.max_corner, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"{name} corners must have shape (3,), got {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi < lo):
        raise ValueError(f"{name}: corners must be finite with max_corner >= min_corner")
    return pose, lo, hi


def subsample_evenly(points: np.ndarray, max_count: int) -> np.ndarray:
    """Return at most ``max_count`` rows of ``points``, evenly spaced in index order (deterministic)."""
    n = len(points)
    if n <= max_count:
        return points
    idx = (np.arange(max_count, dtype=np.int64) * n) // max_count
    return points[idx]


def write_views_rrd(
    path: str | Path,
    views: Sequence[RrdView],
    *,
    application_id: str = "avlib",
    table_points: np.ndarray | None = None,
    boxes: Sequence[RrdBox] = (),
    max_unexplored: int = 200_000,
) -> Path:
    """Write an active-vision episode to a rerun ``.rrd`` file and return its path.

    Layout (world z-up, metres; sequence timeline ``"view"`` = 0..V-1):
      static: ``world`` ViewCoordinates RIGHT_HAND_Z_UP; ``world/table`` Points3D (if ``table_points``).
      per step: ``world/camera`` Transform3D (parent-from-child = world-from-camera),
      ``world/camera/image`` Pinhole (K, [W, H], RDF), ``world/camera/image/depth`` DepthImage (meter=1,
      NaN/inf -> 0 = no data), ``world/object`` and ``world/unexplored`` Points3D, ``world/camera_path``
      LineStrips3D of camera positions so far, ``log`` TextLog of the label (plus a WARN entry if the
      unexplored points were subsampled evenly to ``max_unexplored``).
      last step: ``world/grasp/<label>`` Transform3D (box pose) + Boxes3D (box-frame corners) per box.

    All inputs are validated before the file is created (ValueError on bad shapes / values). The recording
    uses its own ``RecordingStream`` (no global state) and the file is finalised (footer written) on return.
    """
    import rerun as rr

    path = Path(path)
    checked, table, checked_boxes = _check_rrd_inputs(views, table_points, boxes, max_unexplored)

    path.parent.mkdir(parents=True, exist_ok=True)
    recording_id = str(uuid.uuid4())  # kept to verify the file after writing
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.save(path)  # attach the file sink before logging anything
    try:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if table is not None:
            rec.log("world/table", rr.Points3D(table, colors=TABLE_COLOR, radii=TABLE_RADIUS), static=True)
        cam_positions: list[np.ndarray] = []
        for step, (view, checked_view) in enumerate(zip(views, checked)):
            rec.set_time(VIEW_TIMELINE, sequence=step)
            _log_view(rec, view, checked_view, cam_positions, max_unexplored)
        for box, (pose, lo, hi) in zip(boxes, checked_boxes):
            _log_box(rec, box.label, pose, lo, hi)
        rec.flush()
    finally:
        rec.disconnect()  # closes the file sink and writes the footer
    _check_rrd_complete(path, recording_id)
    return path


def _check_rrd_inputs(views: Sequence[RrdView], table_points: np.ndarray | None, boxes: Sequence[RrdBox],
                      max_unexplored: int) -> tuple[list[_CheckedView], np.ndarray | None, list[_CheckedBox]]:
    """Validate every input of `write_views_rrd` (ValueError on bad shapes / values) before a file is created.

    Returns (checked views: pose, K, depth, object points, unexplored points; table points (N,3) world m or None;
    checked boxes: world-from-box pose, min corner, max corner in m).
    """
    if len(views) == 0:
        raise ValueError("views must contain at least one RrdView")
    if isinstance(max_unexplored, bool) or not isinstance(max_unexplored, (int, np.integer)) or max_unexplored < 1:
        raise ValueError(f"max_unexplored must be a positive int, got {max_unexplored!r}")
    checked = [_check_view(i, v) for i, v in enumerate(views)]
    table = None if table_points is None else _check_points("table_points", table_points)
    checked_boxes = [_check_box(i, b) for i, b in enumerate(boxes)]
    labels = [b.label for b in boxes]
    if len(set(labels)) != len(labels):
        raise ValueError(f"box labels must be unique, got {labels}")
    return checked, table, checked_boxes


def _log_pose(rec: RecordingStream, entity: str, pose: np.ndarray) -> None:
    """Log a world-from-frame 4x4 pose as the entity's Transform3D (parent-from-child)."""
    import rerun as rr

    rec.log(
        entity,
        rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3], relation=rr.TransformRelation.ParentFromChild),
    )


def _log_view(rec: RecordingStream, view: RrdView, checked_view: _CheckedView, cam_positions: list[np.ndarray],
              max_unexplored: int) -> None:
    """Log one view at the current step: label, camera pose and pinhole (RDF), depth (m), fused object and
    unexplored points (world m; unexplored subsampled evenly to max_unexplored, with a WARN log), and the camera
    path so far (appends this camera's position, world m, to `cam_positions`)."""
    import rerun as rr

    pose, K, depth, obj, unx = checked_view
    rec.log("log", rr.TextLog(view.label, level=rr.TextLogLevel.INFO))
    _log_pose(rec, "world/camera", pose)
    rec.log(
        "world/camera/image",
        rr.Pinhole(
            image_from_camera=K,
            resolution=[view.width, view.height],
            camera_xyz=rr.ViewCoordinates.RDF,
        ),
    )
    rec.log("world/camera/image/depth", rr.DepthImage(depth, meter=1.0))
    rec.log("world/object", rr.Points3D(obj, colors=OBJECT_COLOR, radii=OBJECT_RADIUS))
    if len(unx) > max_unexplored:
        rec.log(
            "log",
            rr.TextLog(
                f"world/unexplored: subsampled evenly from {len(unx)} to {max_unexplored} points",
                level=rr.TextLogLevel.WARN,
            ),
        )
        unx = subsample_evenly(unx, max_unexplored)
    rec.log("world/unexplored", rr.Points3D(unx, colors=UNEXPLORED_COLOR, radii=UNEXPLORED_RADIUS))
    cam_positions.append(pose[:3, 3])
    rec.log(
        "world/camera_path",
        rr.LineStrips3D([np.array(cam_positions)], colors=CAMERA_PATH_COLOR, radii=CAMERA_PATH_RADIUS),
    )


def _log_box(rec: RecordingStream, label: str, pose: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Log one box as world/grasp/<label>: its world-from-box pose and its box-frame corners (m)."""
    import rerun as rr

    entity = "world/grasp/" + rr.escape_entity_path_part(label)
    _log_pose(rec, entity, pose)
    rec.log(
        entity,
        rr.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2], colors=BOX_COLOR, labels=[label]),
    )


def _check_rrd_complete(path: Path, recording_id: str) -> None:
    """Raise RuntimeError unless ``path`` is a finalised .rrd holding ``recording_id`` (read back from disk).

    Catches e.g. rerun being disabled via ``RERUN=off`` (nothing written, or a stale file left in place).
    """
    from rerun.chunk import RrdReader

    if not path.is_file():
        raise RuntimeError(f"rerun did not write {path} (is logging disabled, e.g. RERUN=off?)")
    try:
        from rerun_bindings import check_for_rrd_footer
    except ImportError:  # pragma: no cover - binding moved in a future rerun
        check_for_rrd_footer = None
    if check_for_rrd_footer is not None and not check_for_rrd_footer(path):
        raise RuntimeError(f"{path} has no rrd footer: the recording was not finalised")
    ids = [r.recording_id for r in RrdReader(str(path)).recordings()]
    if ids != [recording_id]:
        raise RuntimeError(f"{path} holds recordings {ids}, expected only {recording_id} (stale file?)")


class RrdSummary(TypedDict):
    """What `rrd_summary` reads back from a recording (see there)."""

    application_id: str
    recording_id: str
    entities: list[str]
    static_entities: list[str]
    steps: list[int]
    num_steps: int
    point_counts: dict[str, list[int | None]]
    camera_path_lengths: list[int | None]
    log_texts: list[list[str]]


# (entity, component) -> [(step, row id bytes, value)]
_StepRows = dict[tuple[str, str], list[tuple[int, bytes, Any]]]


def rrd_summary(path: str | Path) -> RrdSummary:
    """Read a .rrd back (rerun.chunk.RrdReader) and summarise it.

    Returns a dict with
      ``application_id``, ``recording_id``: of the first recording store in the file;
      ``entities``: sorted entity paths (no leading "/", internal ``__*`` entities excluded);
      ``static_entities``: the subset that has static data;
      ``steps``: sorted distinct values of the "view" timeline; ``num_steps``: their count;
      ``point_counts``: {entity: [number of Points3D positions at each step]} for every entity with Points3D
        on the "view" timeline (None where the entity has no row at that step);
      ``camera_path_lengths``: vertices of the ``world/camera_path`` strip at each step (None if absent);
      ``log_texts``: [[TextLog texts of ``log`` at that step, in logging order] per step].
    """
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    recs = reader.recordings()
    if not recs:
        raise ValueError(f"{path} contains no recording")
    store = recs[0]
    entities, static_entities, steps, per_step = _read_step_rows(reader, store)

    step_list = sorted(steps)
    index = {t: i for i, t in enumerate(step_list)}

    def latest(ent: str, comp: str) -> list[Any]:
        out: list[Any] = [None] * len(step_list)
        for t, _rid, val in sorted(per_step.get((ent, comp), []), key=lambda r: (r[0], r[1])):
            out[index[t]] = val  # last row (by row id) at a step wins, like rerun's latest-at
        return out

    point_counts = {e: latest(e, c) for (e, c) in per_step if c == "Points3D:positions"}
    log_texts: list[list[str]] = [[] for _ in step_list]
    for t, _rid, val in sorted(per_step.get(("log", "TextLog:text"), []), key=lambda r: (r[0], r[1])):
        log_texts[index[t]].extend(val)
    return {
        "application_id": store.application_id,
        "recording_id": store.recording_id,
        "entities": sorted(entities),
        "static_entities": sorted(static_entities),
        "steps": step_list,
        "num_steps": len(step_list),
        "point_counts": dict(sorted(point_counts.items())),
        "camera_path_lengths": latest("world/camera_path", "LineStrips3D:strips"),
        "log_texts": log_texts,
    }


def _read_step_rows(reader: Any, store: Any) -> tuple[set[str], set[str], set[int], _StepRows]:
    """One pass over the chunks of `store`: (entities, entities with static data, steps of the "view" timeline,
    per (entity, component) the (step, row id, value) rows of Points3D counts, first-strip vertex counts of
    LineStrips3D and TextLog texts)."""
    import pyarrow.compute as pc

    entities: set[str] = set()
    static_entities: set[str] = set()
    steps: set[int] = set()
    # (entity, component) -> list of (step, row_id bytes, value)
    per_step: _StepRows = {}
    wanted = {"Points3D:positions": "count", "LineStrips3D:strips": "strip_len", "TextLog:text": "text"}

    for chunk in reader.stream(store=store):
        ent = chunk.entity_path.lstrip("/")
        if ent.startswith("__"):
            continue
        entities.add(ent)
        if chunk.is_static:
            static_entities.add(ent)
            continue
        if VIEW_TIMELINE not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        times = batch.column(VIEW_TIMELINE).to_pylist()
        steps.update(t for t in times if t is not None)
        row_ids = batch.column("rerun.controls.RowId").to_pylist()
        for comp, kind in wanted.items():
            if comp not in batch.schema.names:
                continue
            col = batch.column(comp)
            if kind == "count":
                vals = pc.list_value_length(col).to_pylist()
            elif kind == "strip_len":  # list<strip: list<vec3>> -> vertices of the first strip
                vals = [None if row is None or len(row) == 0 else len(row[0]) for row in col.to_pylist()]
            else:
                vals = col.to_pylist()
            bucket = per_step.setdefault((ent, comp), [])
            for t, rid, val in zip(times, row_ids, vals):
                if t is not None and val is not None:
                    bucket.append((t, rid, val))
    return entities, static_entities, steps, per_step
