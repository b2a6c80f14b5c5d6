"""Invariants of the golden comparison and the scan record, checked with hypothesis."""

from __future__ import annotations

import numpy as np
import polars as pl
from hypothesis import given, settings
from hypothesis import strategies as st

from replay.check import TOLERANCES, compare
from replay.reader import Scan, _scan_from_pieces
from replay.results import COLUMNS, KEY_COLUMNS

_FLOAT = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)


def _row(tree: int, dist: float, model: str, values: list[float]) -> dict[str, object]:
    row: dict[str, object] = {"tree_id": tree, "distance_m": dist, "model": model}
    for col, v in zip([c for c in COLUMNS if c not in KEY_COLUMNS], values, strict=False):
        row[col] = int(v) if col.startswith("n_points") else v
    return row


_ROWS = st.lists(
    st.tuples(
        st.integers(0, 50),
        st.sampled_from([2.44, 4.88, 7.32]),
        st.sampled_from(["paper", "so3", "rigid"]),
        st.lists(_FLOAT, min_size=len(COLUMNS) - 3, max_size=len(COLUMNS) - 3),
    ),
    min_size=1,
    max_size=12,
    unique_by=lambda r: (r[0], r[1], r[2]),
)


def _table(rows: list[dict[str, object]]) -> pl.DataFrame:
    return pl.DataFrame(rows).select(COLUMNS)


@settings(max_examples=60, deadline=None)
@given(_ROWS)
def test_a_table_matches_itself(raw: list) -> None:
    rows = [_row(*r) for r in raw]
    assert compare({"rows": rows, "totals": {}}, _table(rows), {}) == []


@settings(max_examples=60, deadline=None)
@given(_ROWS, st.data())
def test_any_change_beyond_tolerance_is_reported(raw: list, data: st.DataObject) -> None:
    rows = [_row(*r) for r in raw]
    k = data.draw(st.integers(0, len(rows) - 1))
    col = data.draw(st.sampled_from(sorted(TOLERANCES)))
    changed = [dict(r) for r in rows]
    step = TOLERANCES[col] * 2 + (1 if col.startswith("n_points") else 1e-3)
    value = changed[k][col]
    changed[k][col] = type(value)(value + step)  # type: ignore[operator]
    drifts = compare({"rows": rows, "totals": {}}, _table(changed), {})
    key = tuple(rows[k][c] for c in KEY_COLUMNS)
    assert [(d.key, d.column) for d in drifts] == [(key, col)]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(1, 400), min_size=1, max_size=3), st.floats(1.6e9, 1.8e9))
def test_scan_times_keep_every_point_in_order(sizes: list[int], t0: float) -> None:
    """Pieces of one rotation become one scan; each point's time is its piece's host time + offset."""
    rng = np.random.default_rng(len(sizes))
    pieces, expected = [], []
    for i, n in enumerate(sizes):
        arr = rng.normal(size=(n, 8)).astype(np.float32)
        arr[:, 4] = np.sort(rng.uniform(-0.2, 0.0, n)).astype(np.float32)
        host = t0 + 0.2 * i
        pieces.append((host, arr))
        expected.append(host + arr[:, 4].astype(np.float64))
    scan = _scan_from_pieces(3, 123, pieces, 10)
    assert isinstance(scan, Scan) and scan.points.shape == (sum(sizes), 3)
    np.testing.assert_array_equal(scan.points, np.concatenate([p[:, :3] for _, p in pieces]))
    # float32 offsets over a rotation: well under a microsecond.
    np.testing.assert_allclose(scan.times(), np.concatenate(expected), rtol=0, atol=1e-6)
