"""Metrics on hand-made episode tables with known answers."""
import pandas as pd
import pytest

from avlib.metrics import average_steps, success_curves


def table():
    rows = [("a", "random", True, 0), ("a", "random", True, 2), ("a", "random", False, 5), ("a", "random", True, 5),
            ("a", "bfs", True, 1), ("a", "bfs", True, 1), ("a", "bfs", True, 2), ("a", "bfs", True, 1)]
    return pd.DataFrame(rows, columns=["object", "policy", "success", "steps"])


def test_success_curve_fractions():
    c = success_curves(table())
    r = c[c.policy == "random"].set_index("step")["fraction"]
    assert r.tolist() == [0.25, 0.25, 0.5, 0.5, 0.5, 0.75]
    b = c[c.policy == "bfs"].set_index("step")["fraction"]
    assert b.tolist() == [0.0, 0.75, 1.0, 1.0, 1.0, 1.0]
    assert set(c["n"]) == {4}


def test_failures_count_as_six():
    a = average_steps(table()).set_index("policy")
    assert a.loc["random", "average_steps"] == pytest.approx((0 + 2 + 6 + 5) / 4)
    assert a.loc["random", "success_rate"] == pytest.approx(0.75)
    assert a.loc["bfs", "average_steps"] == pytest.approx(1.25)


def test_missing_columns_error():
    with pytest.raises(ValueError, match="lacks column"):
        success_curves(pd.DataFrame({"object": ["a"]}))
