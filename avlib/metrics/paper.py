"""The paper's published numbers and claims that `avlib.metrics.comparison` sets ours against.

Source: Natarajan, Brown & Calli (2021), Front. Robot. AI 8:696587, section 5.1 (classes, Figures 10-11, the
ranking sentences) and section 5.2 (Table 1). Keys are YCB id prefixes ("005", "072-a"); docs/method.md M7.5
lists the same values.
"""
from __future__ import annotations

#: Figure 10 legend, "policy (average steps)" with failures = 6, per (object prefix, policy). The values are
#: printed only inside the figure's image; the paper's text has none of them, so none are encoded here.
#: Add {("025", "heuristic3d"): 1.1, ...} read from the published figure to get a "paper" value in the table.
PAPER_FIG10_AVERAGE_STEPS: dict[tuple[str, str], float] = {}

#: Figure 11, policy/BFS ratio per (class, policy, step). Bar chart only, no numbers in the text: none encoded.
PAPER_FIG11_RATIOS: dict[tuple[str, str, int], float] = {}

#: Table 1 (section 5.2), per object: information gain nVPs, nEffSteps; 3D heuristic nSteps; steps reduction %;
#: information-gain and 3D-heuristic time per search (s); time reduction %.
PAPER_TABLE1_COLUMNS = ("nVPs", "nEffSteps", "nSteps", "steps_reduction_pct", "infogain_time_s",
                        "heuristic3d_time_s", "time_reduction_pct")
PAPER_TABLE1 = {
    "005": (1.0, 2.3, 1.0, 57, 22, 3, 86),
    "006": (0.92, 2.1, 1.4, 33, 35, 10, 71),
    "008": (1.0, 2.8, 1.6, 43, 26, 5, 81),
    "010": (1.2, 3.3, 2.0, 39, 22, 5.5, 75),
    "013": (1.0, 2.3, 2.0, 13, 9, 4, 56),
    "024": (1.0, 2.9, 1.0, 66, 14, 3, 79),
    "025": (1.0, 2.3, 1.0, 57, 17, 3, 82),
    "035": (1.2, 2.9, 2.2, 24, 54, 19, 65),
    "072-a": (1.6, 4.7, 3.0, 36, 75, 28, 63),
}
#: Table 1's "Average" row: mean steps reduction 41 %, mean time reduction 73 % (also in section 5.2's text)
PAPER_TABLE1_AVERAGE = {"steps_reduction_pct": 41, "time_reduction_pct": 73}

#: Section 5.1: "the 3D Heuristic performed the best, followed by the self-supervised learning approaches,
#: Q-Learning and the 2D Heuristic" (best first; a tuple is one place); "all methods consistently outperformed
#: random"; brick is not placed.
PAPER_RANKING = (("heuristic3d",), ("pca_lda", "pca_lr"), ("dqn",), ("heuristic2d",))
#: Section 5.1: "For half of the objects we tested, the 3D Heuristic performed best, while for objects 003, 010,
#: 013, 021, 025, and 055 another algorithm performed better" (the other half of the 12).
PAPER_3D_NOT_BEST = ("003", "010", "013", "021", "025", "055")
PAPER_3D_BEST = ("005", "006", "008", "024", "035", "072-a")
#: Section 5.1: "even brick policy was able to find successful grasps for all objects except for the toy
#: airplane object (072-a)"
PAPER_BRICK_UNSOLVED = ("072-a",)
#: Section 5.1: 072-a "was the only object tested for which most algorithms did not achieve at least 80% optimal
#: performance by step 5, as well as having the lowest random to BFS ratio at step 5"
PAPER_HARDEST = "072-a"
HARDEST_STEP = 5
HARDEST_MIN_RATIO = 0.80


def prefix(object_id: str) -> str:
    """The YCB id prefix the paper uses: "072-a_toy_airplane" -> "072-a"."""
    return str(object_id).split("_", 1)[0]
