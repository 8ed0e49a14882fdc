"""The 2-D heuristic, the 3-D heuristic and the information-gain baseline (docs/method.md M4.4-M4.6,
paper 4.2.1-4.2.3).

Each policy is built with an optional AvConfig (else the state's, else the paper preset) and keyword
options; `choose(state, path)` reads `state.object_points`, `state.unexplored_points` (world m, including the
layers below the table top), `state.table_height` and the current viewpoint `path[-1]`. After each call the
policy's `last` attribute holds a `Trace` of what it scored (for tests, notebooks and debugging).

Invalid moves (polar > 85 deg) score 0 in both step-wise heuristics. Their choice is therefore always valid,
as the original's was in practice: N, NE and NW are valid from every valid viewpoint, an all-zero 2-D score
picks N and an all-zero 3-D score (all valid moves normalised to 100) picks NE.

Choices where the specification leaves room: "table height" is `state.table_height` (the segmented plane;
the original used the configured 0.125 m, the same in simulation); the useful points keep the order of
`state.unexplored_points` before the stride is applied; box and patch frames come from
`avlib.perception.normals.tangent_frames` (calcTfFromNormal); rounding is C++ std::round (halves up).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from scipy import ndimage

from avlib.config import AvConfig, CameraConfig, paper
from avlib.geometry import (
    DIRECTIONS,
    Viewpoint,
    camera_pose,
    effective_steps,
    invert,
    is_valid,
    move,
    viewpoint_position,
)
from avlib.policies.base import PolicyError
from avlib.policies.visibility import (
    VisibilityModel,
    estimate_normals,
    round_half_up,
    sample_stride,
    useful_unexplored,
)

if TYPE_CHECKING:
    from avlib.perception.state import EnvironmentState

DIAGONALS = frozenset({1, 3, 5, 7})  # NE, SE, SW, NW


@dataclass
class Trace:
    """What a heuristic scored in its last decision.

    candidates: the viewpoint scored per entry (per direction N..NW, or the 34 information-gain views);
    valid: validity per entry; raw: white pixels (2-D) or visible sampled points (3-D, info gain) per entry;
    scores: what the decision compared (2-D: raw; 3-D: normalised 0..100); order: 3-D sorted directions;
    lookahead: the 3-D 40 deg look-ahead ran (raw and scores then hold the 20 deg + 40 deg unions);
    n_useful: useful unexplored points; stride: sampling stride; choice: the returned index.
    """

    candidates: list[Viewpoint]
    valid: np.ndarray
    raw: np.ndarray
    scores: np.ndarray
    choice: int
    n_useful: int = 0
    stride: int = 1
    lookahead: bool = False
    raw_step: np.ndarray | None = None  # 3-D: the 20 deg counts before any look-ahead
    order: list[int] = field(default_factory=list)


def _config(policy_cfg: AvConfig | None, state: EnvironmentState) -> AvConfig:
    return policy_cfg or getattr(state, "config", None) or paper()


def _current(path: Sequence[Viewpoint]) -> Viewpoint:
    if not path:
        raise PolicyError("choose() needs the path so far with the current viewpoint last (got an empty path)")
    return path[-1]


def _points(a) -> np.ndarray:
    return np.asarray(a, float).reshape(-1, 3)


def _first_valid_argmax(scores: np.ndarray, valid: np.ndarray) -> int:
    """First maximum among the valid entries (first maximum overall if none is valid)."""
    if not valid.any():
        return int(np.argmax(scores))
    s = np.where(valid, scores, -np.inf)
    return int(np.argmax(s))


# ---------------------------------------------------------------------------------------------------------
# 4.5.3 step 5: direction sort


def direction_before(a: tuple[int, float], b: tuple[int, float], diagonal_pref: bool = True,
                     margin: float = 20.0) -> bool:
    """compareDirections: does (direction, score) `a` sort before `b`?

    With the diagonal preference: same class (both diagonal or both straight) -> higher score first; a
    diagonal against a straight direction -> the higher score wins only if it leads by >= margin, else the
    diagonal wins. Without it: higher score first."""
    (da, sa), (db, sb) = a, b
    if not diagonal_pref or ((da in DIAGONALS) == (db in DIAGONALS)):
        return sa > sb
    if abs(sa - sb) >= margin:
        return sa > sb
    return da in DIAGONALS


def insertion_sort(items: Sequence, before: Callable[[object, object], bool]) -> list:
    """libstdc++ std::__insertion_sort (what std::sort does for <= 16 elements), step for step, so that a
    comparator that is not a strict weak ordering gives the same order as the original C++.

    For i = 1..n-1: if before(a_i, a_0), move a_i to the front; else shift it left while before(a_i, left
    neighbour) (the unguarded linear insert)."""
    a = list(items)
    for i in range(1, len(a)):
        val = a[i]
        if before(val, a[0]):
            a[1:i + 1] = a[0:i]
            a[0] = val
        else:
            j = i
            while before(val, a[j - 1]):
                a[j] = a[j - 1]
                j -= 1
            a[j] = val
    return a


def sort_directions(scores: Sequence[float], diagonal_pref: bool = True, margin: float = 20.0) -> list[int]:
    """The 8 directions (0..7) in the order the original's std::sort leaves them (first = its choice)."""
    entries = list(enumerate(scores))
    out = insertion_sort(entries, lambda a, b: direction_before(a, b, diagonal_pref, margin))
    return [d for d, _ in out]


# ---------------------------------------------------------------------------------------------------------
# 4.4 2-D heuristic


def close_binary(img: np.ndarray, size: int = 19, border: str = "opencv") -> np.ndarray:
    """Morphological closing (dilation, then erosion) with a size x size square centred on the pixel (size odd).

    border="opencv" (default, = the original's cv::morphologyEx): outside the image counts as black for the
    dilation and as white for the erosion, so the border does not erode anything. border="scipy"
    (= scipy.ndimage.binary_closing): outside is black for both, which erodes every white pixel within
    size // 2 of the image border. Separable min/max filters over the white pixels' bounding box grown by
    2 (size // 2) (the result cannot reach further), with the erosion's border value only on the sides where
    that box meets the image border; equal to binary_dilation + binary_erosion with a square structure."""
    if border not in ("opencv", "scipy"):
        raise ValueError(f"border must be 'opencv' or 'scipy', got {border!r}")
    if size < 1 or size % 2 == 0:
        raise ValueError(f"closing kernel size must be odd and positive, got {size}")
    im = np.asarray(img, bool)
    out = np.zeros(im.shape, bool)
    rows, cols = np.flatnonzero(im.any(axis=1)), np.flatnonzero(im.any(axis=0))
    if len(rows) == 0:
        return out
    h = size // 2
    H, W = im.shape
    r0, r1 = max(0, rows[0] - 2 * h), min(H, rows[-1] + 2 * h + 1)
    c0, c1 = max(0, cols[0] - 2 * h), min(W, cols[-1] + 2 * h + 1)
    dil = ndimage.maximum_filter(im[r0:r1, c0:c1].view(np.uint8), size=size, mode="constant", cval=0)
    edge = 1 if border == "opencv" else 0
    pad = ((edge if r0 == 0 else 0, edge if r1 == H else 0), (edge if c0 == 0 else 0, edge if c1 == W else 0))
    dil = np.pad(dil, h, mode="constant", constant_values=pad)
    ero = ndimage.minimum_filter(dil, size=size, mode="constant", cval=0)
    out[r0:r1, c0:c1] = ero[h:-h, h:-h].view(bool) if h else ero.view(bool)
    return out


def project_mask(points: np.ndarray, T_wc: np.ndarray, cam: CameraConfig, offset: int = 1) -> np.ndarray:
    """Binary image of the pixels hit by the points: pixel = (round(u) - offset, round(v) - offset) with
    u = fx X / Z + cx (the original's -1 offset by default); points behind the camera are dropped."""
    img = np.zeros((cam.height, cam.width), bool)
    P = _points(points)
    if len(P) == 0:
        return img
    Tcw = invert(T_wc)
    pc = P @ Tcw[:3, :3].T + Tcw[:3, 3]
    front = pc[:, 2] > 1e-9
    pc = pc[front]
    u = round_half_up(cam.fx * pc[:, 0] / pc[:, 2] + cam.cx).astype(np.int64) - offset
    v = round_half_up(cam.fy * pc[:, 1] / pc[:, 2] + cam.cy).astype(np.int64) - offset
    ok = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
    img[v[ok], u[ok]] = True
    return img


class Heuristic2D:
    """2-D heuristic (4.4): per direction, white pixels of closed(unexplored image) minus closed(object image)
    at the 20 deg candidate pose; first maximum in order N..NW.

    Options: kernel (19), crop_margin (0.05 m above the object top), border ("opencv" | "scipy", see
    close_binary), pixel_offset (1)."""

    name = "heuristic2d"

    def __init__(self, config: AvConfig | None = None, *, kernel: int = 19, crop_margin: float = 0.05,
                 border: str = "opencv", pixel_offset: int = 1):
        if border not in ("opencv", "scipy"):
            raise PolicyError(f"heuristic2d border must be 'opencv' or 'scipy', got {border!r}")
        self.config = config
        self.kernel, self.crop_margin, self.border = int(kernel), float(crop_margin), border
        self.pixel_offset = int(pixel_offset)
        self.last: Trace | None = None

    def reset(self, seed: int) -> None:
        pass

    def scores(self, state: EnvironmentState, viewpoint: Viewpoint) -> Trace:
        """Scores of the 8 one-step moves from `viewpoint` (choice = first maximum among valid moves)."""
        cfg = _config(self.config, state)
        obj, unexp = _points(state.object_points), _points(state.unexplored_points)
        if len(obj):
            z = unexp[:, 2]
            unexp = unexp[(z >= obj[:, 2].min()) & (z <= obj[:, 2].max() + self.crop_margin)]
        cands = [move(viewpoint, d, cfg.viewsphere.step_deg) for d in range(8)]
        valid = np.array([is_valid(c, cfg.viewsphere) for c in cands])
        raw = np.zeros(8)
        for d in np.flatnonzero(valid):
            T = camera_pose(cands[d], cfg.viewsphere)
            iu = close_binary(project_mask(unexp, T, cfg.camera, self.pixel_offset), self.kernel, self.border)
            io = close_binary(project_mask(obj, T, cfg.camera, self.pixel_offset), self.kernel, self.border)
            raw[d] = np.count_nonzero(iu & ~io)
        choice = _first_valid_argmax(raw, valid)
        return Trace(cands, valid, raw, raw.copy(), choice)

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        self.last = self.scores(state, _current(path))
        return self.last.choice


# ---------------------------------------------------------------------------------------------------------
# shared by the 3-D heuristic and information gain


class UsefulVisibility:
    """The sampled useful points of one state and their visibility model (built once per decision).

    mode "grasp": the 3-D heuristic's useful set (boxes along the object normals, 4.5.1); mode "all": every
    unexplored point at least `table_margin` above the table (information gain). Samples = useful[::stride]
    with stride = max(1, round(N_useful / max_samples)), in the order of state.unexplored_points."""

    def __init__(self, state: EnvironmentState, config: AvConfig, mode: str, max_samples: int,
                 table_margin: float = 0.01, box_half: tuple[float, float, float] = (0.08, 0.015, 0.015),
                 patch: float = 2.0, mutual: bool = True, credit_outside_image: bool = False,
                 k_normals: int = 10):
        self.config, self.credit_outside_image = config, credit_outside_image
        obj, unexp = _points(state.object_points), _points(state.unexplored_points)
        h = float(state.table_height)
        self.n_object = len(obj)
        normals = estimate_normals(obj, k_normals) if len(obj) else np.zeros((0, 3))
        if mode == "grasp":
            mask = useful_unexplored(obj, normals, unexp, h, box_half, table_margin)
        elif mode == "all":
            mask = unexp[:, 2] >= h + table_margin
        else:
            raise ValueError(f"mode must be 'grasp' or 'all', got {mode!r}")
        self.useful = unexp[mask]
        self.stride = sample_stride(len(self.useful), max_samples)
        self.samples = self.useful[::self.stride]
        self.model = VisibilityModel(obj, normals, unexp, config.perception.voxel, patch, mutual)

    def visible(self, vp: Viewpoint) -> np.ndarray:
        """Boolean mask over the samples: the points a view at `vp` is predicted to free (inside its image, by
        the occlusion update's own test, and not hidden; with credit_outside_image also those outside it)."""
        cam = viewpoint_position(vp, self.config.viewsphere)
        fr = None if self.credit_outside_image else (camera_pose(vp, self.config.viewsphere), self.config.camera)
        return self.model.visible(self.samples, cam, fr)

    def counts(self, viewpoints: Sequence[Viewpoint]) -> np.ndarray:
        return np.array([int(self.visible(vp).sum()) for vp in viewpoints])


# ---------------------------------------------------------------------------------------------------------
# 4.5 3-D heuristic


class Heuristic3D:
    """3-D heuristic (4.5): visible useful unexplored points per 20 deg move, 40 deg look-ahead when every
    move sees few, scores normalised to 0..100, then the original's diagonal-preferring sort.

    Options: max_samples (1000), threshold (0.15: look-ahead iff max visible * stride < int(threshold *
    object points)), lookahead (True), diagonal_pref (True), margin (20), box_half ((0.08, 0.015, 0.015) m),
    table_margin (0.01 m), patch (2 voxels: object patch side), mutual (True: stage-2 mutual occlusion),
    credit_outside_image (False: only points inside the candidate's image count, as the occlusion update frees
    no other; True: the original's rule, which also counts points outside it)."""

    name = "heuristic3d"

    def __init__(self, config: AvConfig | None = None, *, max_samples: int = 1000, threshold: float = 0.15,
                 lookahead: bool = True, diagonal_pref: bool = True, margin: float = 20.0,
                 box_half: tuple[float, float, float] = (0.08, 0.015, 0.015), table_margin: float = 0.01,
                 patch: float = 2.0, mutual: bool = True, credit_outside_image: bool = False):
        self.config = config
        self.max_samples, self.threshold, self.lookahead = int(max_samples), float(threshold), bool(lookahead)
        self.diagonal_pref, self.margin = bool(diagonal_pref), float(margin)
        self.box_half, self.table_margin = tuple(float(b) for b in box_half), float(table_margin)
        self.patch, self.mutual = float(patch), bool(mutual)
        self.credit_outside_image = bool(credit_outside_image)
        self.last: Trace | None = None

    def reset(self, seed: int) -> None:
        pass

    def visibility(self, state: EnvironmentState) -> UsefulVisibility:
        """The useful samples and visibility model this policy uses for `state`."""
        return UsefulVisibility(state, _config(self.config, state), "grasp", self.max_samples, self.table_margin,
                                self.box_half, self.patch, self.mutual, self.credit_outside_image)

    def scores(self, state: EnvironmentState, viewpoint: Viewpoint) -> Trace:
        cfg = _config(self.config, state)
        uv = self.visibility(state)
        step = cfg.viewsphere.step_deg
        cands = [move(viewpoint, d, step) for d in range(8)]
        valid = np.array([is_valid(c, cfg.viewsphere) for c in cands])
        vis = [uv.visible(c) if ok else np.zeros(len(uv.samples), bool) for c, ok in zip(cands, valid)]
        raw_step = np.array([v.sum() for v in vis], float)
        M = raw_step.max()
        min_pts = int(self.threshold * uv.n_object)
        ahead = bool(self.lookahead and M * uv.stride < min_pts)
        if ahead:  # the 40 deg pose's validity is not checked (as in the original)
            vis = [v | uv.visible(move(viewpoint, d, 2 * step)) if valid[d] else v for d, v in enumerate(vis)]
        raw = np.array([v.sum() for v in vis], float)
        M = raw.max()
        if M > 0:
            norm = round_half_up(100.0 * raw / M)
        else:  # the original sets all 8 to 100; invalid ones stay 0 here (same choice: NE)
            norm = np.where(valid, 100.0, 0.0)
        order = sort_directions(norm, self.diagonal_pref, self.margin)
        choice = next((d for d in order if valid[d]), order[0])  # = order[0] (see the module docstring)
        return Trace(cands, valid, raw, norm, int(choice), len(uv.useful), uv.stride, ahead, raw_step, order)

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        self.last = self.scores(state, _current(path))
        return self.last.choice


# ---------------------------------------------------------------------------------------------------------
# 4.6 information gain


def _infogain_viewpoints() -> tuple[Viewpoint, ...]:
    vps = [Viewpoint(180.0, 180.0 / 6.5)]
    vps += [Viewpoint(float(a), 22.5) for a in range(0, 360, 40)]
    for polar in (45.0, 67.5):
        vps += [Viewpoint(float(a), polar) for a in range(60, 301, 20) if a != 180]
    return tuple(vps)


INFOGAIN_VIEWPOINTS: tuple[Viewpoint, ...] = _infogain_viewpoints()
"""The 34 fixed views (4.6): 0 home (180, 180/6.5); 1-9 polar 22.5 at azimuth 0, 40, ..., 320; 10-21 polar 45
and 22-33 polar 67.5 at azimuth 60, 80, ..., 300 without 180."""


class InfoGain:
    """Information-gain baseline (Arruda-style, 4.6): score all 34 fixed views by the number of visible
    sampled unexplored points (every unexplored point >= table + 1 cm, stride max(1, round(N/2000)));
    jump to the first maximum (no distance cost; the current view is scored too).

    Options: max_samples (2000), table_margin (0.01 m), patch (2 voxels), mutual (True), credit_outside_image
    (False, see Heuristic3D),
    viewpoints (INFOGAIN_VIEWPOINTS)."""

    name = "infogain"

    def __init__(self, config: AvConfig | None = None, *, max_samples: int = 2000, table_margin: float = 0.01,
                 patch: float = 2.0, mutual: bool = True, credit_outside_image: bool = False,
                 viewpoints: Sequence[Viewpoint] = INFOGAIN_VIEWPOINTS):
        self.config = config
        self.max_samples, self.table_margin = int(max_samples), float(table_margin)
        self.patch, self.mutual = float(patch), bool(mutual)
        self.credit_outside_image = bool(credit_outside_image)
        self.viewpoints = tuple(viewpoints)
        if not self.viewpoints:
            raise PolicyError("infogain needs at least one candidate viewpoint")
        self.last: Trace | None = None

    def reset(self, seed: int) -> None:
        pass

    def visibility(self, state: EnvironmentState) -> UsefulVisibility:
        return UsefulVisibility(state, _config(self.config, state), "all", self.max_samples, self.table_margin,
                                patch=self.patch, mutual=self.mutual,
                                credit_outside_image=self.credit_outside_image)

    def scores(self, state: EnvironmentState) -> Trace:
        cfg = _config(self.config, state)
        uv = self.visibility(state)
        raw = uv.counts(self.viewpoints).astype(float)
        valid = np.array([is_valid(v, cfg.viewsphere) for v in self.viewpoints])
        choice = int(np.argmax(raw))
        return Trace(list(self.viewpoints), valid, raw, raw.copy(), choice, len(uv.useful), uv.stride)

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> Viewpoint:
        self.last = self.scores(state)
        return self.viewpoints[self.last.choice]


__all__ = ["Heuristic2D", "Heuristic3D", "InfoGain", "INFOGAIN_VIEWPOINTS", "effective_steps", "Trace",
           "UsefulVisibility", "direction_before", "insertion_sort", "sort_directions", "close_binary",
           "project_mask", "DIAGONALS", "DIRECTIONS"]
