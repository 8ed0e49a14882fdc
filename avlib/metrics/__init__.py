"""From episode tables to the paper's numbers (paper §4.2-4.4): pure table functions (success curves, average
steps with failures = 6, difficulty classes, Figure 11 ratios, Tables 1 and 2), the matplotlib figures, and the
report that writes them all. May import avlib.study (to read result folders), avlib.config and the base modules.
"""
from __future__ import annotations

from avlib.metrics.figures import figure10, figure11, table_figure
from avlib.metrics.report import ReportError, write_report
from avlib.metrics.tables import (
    FAILED_STEPS,
    average_steps,
    difficulty_classes,
    policy_bfs_ratios,
    success_curves,
    table1,
    table2_sim,
)

__all__ = ["FAILED_STEPS", "average_steps", "difficulty_classes", "policy_bfs_ratios", "success_curves", "table1", "table2_sim", "figure10", "figure11", "table_figure", "ReportError", "write_report"]
