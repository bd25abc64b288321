"""The shared-parameter batch benchmark: shape of its report and the agreement it checks first."""

from __future__ import annotations

from sshc.bench_shared import bench_shared_batches, format_shared_table


def test_shared_batch_report_has_every_figure_and_the_states_agree() -> None:
    result = bench_shared_batches(batch_sizes=(1, 8), reps=3)
    assert result["size"] == "paper" and set(result["by_batch"]) == {"1", "8"}
    for row in result["by_batch"].values():
        for key in ("batched_us_per_controller", "loop_us_per_controller", "speedup_vs_loop"):
            assert row[key] > 0.0
        assert row["max_abs_diff"] <= 1e-9
    table = format_shared_table(result)
    assert "Monte Carlo" in table and table.count("x") >= 2
