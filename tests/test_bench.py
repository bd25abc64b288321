"""Shape of the benchmark's result (no timing assertions: timings depend on the machine)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("filterpy")
pytest.importorskip("threadpoolctl")

from sshc.bench import BATCH_SIZES, SIZES, format_table, run_benchmark

ROW_KEYS = {
    "ours_us_p50",
    "ours_us_p99",
    "dense_us_p50",
    "dense_us_p99",
    "filterpy_us_p50",
    "filterpy_us_p99",
    "speedup_vs_filterpy",
    "speedup_vs_dense",
    "n_state",
    "n_meas",
}


def test_quick_benchmark_structure() -> None:
    result = run_benchmark(quick=True)
    json.dumps(result)
    assert set(result) >= {"machine", "sizes", "batched"}
    assert set(result["sizes"]) == set(SIZES)
    for row in result["sizes"].values():
        assert set(row) >= ROW_KEYS
        assert row["max_abs_diff"] <= 1e-9
    assert (result["sizes"]["paper"]["n_state"], result["sizes"]["paper"]["n_meas"]) == (12, 13)
    assert (result["sizes"]["large"]["n_state"], result["sizes"]["large"]["n_meas"]) == (60, 72)
    assert set(result["batched"]["by_batch"]) == {str(b) for b in BATCH_SIZES}
    assert "paper" in format_table(result)
