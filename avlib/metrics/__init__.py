"""From episode tables to the paper's numbers (paper §4.2-4.4): pure table functions (success curves, average
steps with failures = 6, difficulty classes, Figure 11 ratios, Tables 1 and 2), the comparison with the paper's
published values (comparison.py, paper.py), the matplotlib figures, and the report that writes them all. May
import avlib.study (to read result folders), avlib.config and the base modules.
"""
from __future__ import annotations

from avlib.exports import lazy_exports

# public name -> the submodule that defines it (imported on first use: avlib/exports.py)
_EXPORTS = {
    "FAILED_STEPS": "tables", "JUMP_POLICIES": "tables", "average_steps": "tables", "difficulty_classes": "tables",
    "policy_bfs_ratios": "tables", "success_curves": "tables", "table1": "tables", "table2_sim": "tables",
    "figure10": "figures", "figure11": "figures", "table_figure": "figures",
    "comparison_markdown": "comparison", "stepwise_ranking": "comparison",
    "ReportError": "report", "update_readme": "report", "write_report": "report",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
