"""Shape of the benchmark's result (no timing assertions: timings depend on the machine)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("filterpy")
pytest.importorskip("threadpoolctl")

from sshc.bench import BATCH_SIZES, SIZES, format_table, growth_exponents, run_benchmark

ROW_KEYS = {
    "ours_us_p50",
    "ours_us_p99",
    "dense_us_p50",
    "dense_us_p99",
    "filterpy_us_p50",
    "filterpy_us_p99",
    "speedup_vs_filterpy",
    "speedup_vs_dense",
    "ours_transient_us_p50",
    "transient_speedup_vs_filterpy",
    "n_state",
    "n_meas",
}


def test_quick_benchmark_structure() -> None:
    result = run_benchmark(quick=True)
    json.dumps(result)
    assert set(result) >= {"machine", "sizes", "growth", "batched", "batched_shared"}
    growth = result["growth"]
    assert growth["n"] == [12, 26, 56, 106]
    assert set(growth["exponent"]) >= {"ours", "dense", "filterpy"}
    assert set(result["sizes"]) == set(SIZES)
    for row in result["sizes"].values():
        assert set(row) >= ROW_KEYS
        assert row["max_abs_diff"] <= 1e-9
    assert (result["sizes"]["paper"]["n_state"], result["sizes"]["paper"]["n_meas"]) == (12, 13)
    assert (result["sizes"]["large"]["n_state"], result["sizes"]["large"]["n_meas"]) == (60, 72)
    assert set(result["batched"]["by_batch"]) == {str(b) for b in BATCH_SIZES}
    assert "paper" in format_table(result)


def test_growth_exponents_recover_a_power_law() -> None:
    sizes = {
        name: {"n_state": n, "ours_us_p50": 2.0 * n**1.5, "dense_us_p50": 3.0 * n**2}
        for name, n in zip(("a", "b", "c"), (10, 20, 40), strict=True)
    }
    growth = growth_exponents(sizes, ("a", "b", "c"))
    assert growth["n"] == [10, 20, 40]
    assert abs(growth["exponent"]["ours"] - 1.5) < 1e-12
    assert abs(growth["exponent"]["dense"] - 2.0) < 1e-12
    assert "filterpy" not in growth["exponent"]
