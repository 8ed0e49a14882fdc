"""GitHub markdown tables from DataFrames (no tabulate dependency)."""
from __future__ import annotations

import numpy as np
import pandas as pd


def cell(v, digits: int = 2) -> str:
    """One cell: NaN/None as "–", bools as yes/no, floats with `digits` decimals, "|" escaped."""
    if v is None or v is pd.NA or v is pd.NaT or (isinstance(v, (float, np.floating)) and np.isnan(v)):
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}f}"
    return str(v).replace("|", "\\|")


def to_markdown(df: pd.DataFrame, digits: int = 2) -> str:
    """A GitHub markdown table; NaN/None as "–"."""
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(cell(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"
