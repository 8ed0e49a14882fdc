"""Named grasp-synthesiser presets (docs/method.md M3.12, docs/choices.md C27).

"paper" is GraspConfig() (the paper's synthesiser, the default of every study, so the paper's results stay
reproducible). "robust" keeps the paper's antipodal quality (>= 150 deg), width, pitches and collision model and
changes only what keeps contacts off curved, thin and small parts:

- min_height 3 mm instead of 10 mm above the object's lowest seen point (flat tools and small objects are only
  1-3 cm tall, so the 10 mm rule leaves no contact on them);
- a 14 mm instead of a 27 mm contact pad (patch_min_radius 7 mm: the inscribed circle a pad needs fits on a
  handle or a rim, not only on a box face);
- a 1 cm instead of a 5 mm thick patch box (patch_half_thickness: the points of a curved surface within a
  pad's reach along the normal count as support);
- the grasp centre 5.2 mm deeper between the fingers (finger base -> grasp centre 49.9 mm instead of 44.7 mm,
  4.0 mm instead of 9.2 mm short of the tips), so that a low part sits between the pads;
- top-down pinches of the outline of the object's low, flat parts (planar_candidates; avlib.grasp.planar), tried
  after the antipodal pairs: flat tools have no usable horizontal normals in their cloud.

Measured with `python benchmarks/grasp_presets.py` (README, "Novel objects"; docs/choices.md C27): from views all
around at 4 yaws, a grasp the physics trial holds at >= 3 yaws on 17 of the 21 shared objects (paper: 13).
"""
from __future__ import annotations

from avlib.grasp.synthesis import GraspConfig

GRASP_PRESETS: dict[str, dict] = {
    "paper": {},
    "robust": {"min_height": 0.003, "patch_min_radius": 0.007, "patch_half_thickness": 0.01,
               "centre_beyond_finger_base": 0.0499, "planar_candidates": True},
}


def grasp_preset(name: str) -> GraspConfig:
    """The GraspConfig of a named preset ("paper" or "robust"); ValueError naming the presets otherwise."""
    if name not in GRASP_PRESETS:
        raise ValueError(f"unknown grasp preset {name!r}; use one of: {', '.join(GRASP_PRESETS)}")
    return GraspConfig(**GRASP_PRESETS[name])
