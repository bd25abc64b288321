"""The benchmark package (benchmarks/sshc_bench): the shape of its result and its agreement check.

No timing assertions: timings depend on the machine.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("filterpy")
pytest.importorskip("threadpoolctl")

if importlib.util.find_spec("sshc_bench") is None:  # a source checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from sshc.estimation.defaults import default_params
from sshc_bench.batched import BATCH_CASES
from sshc_bench.cli import main
from sshc_bench.models import SIZES, make_params, motion_stream, rest_stream
from sshc_bench.reference import AGREEMENT_TOL, check_agreement, max_disagreement
from sshc_bench.run import growth_exponents
from sshc_bench.single import IMPLEMENTATIONS

ROW_KEYS = {f"{impl}_us_{q}" for impl in IMPLEMENTATIONS for q in ("p50", "p99")} | {
    "default_motion_over_filter",
    "default_rest_over_filter",
    "speedup_vs_filterpy",
    "speedup_vs_dense",
    "transient_speedup_vs_filterpy",
    "default_motion_speedup_vs_filterpy",
    "default_rest_speedup_vs_filterpy",
    "max_abs_diff",
    "filter_vs_dense",
    "filterpy_vs_dense",
    "n_state",
    "n_meas",
    "M",
    "N",
    "d_f",
    "d_c",
}
BATCH_KEYS = {
    "batched_call_us_p50",
    "batched_call_us_p99",
    "loop_call_us_p50",
    "loop_us_per_controller",
    "batched_us_per_controller",
    "controller_steps_per_s",
    "speedup_vs_loop",
    "covariances",
    "max_abs_diff",
}


def test_quick_run_writes_the_json_it_prints(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "bench.json"
    status = main(["--quick", "--sizes", "paper,delay_dc10", "--batch-sizes", "3", "--json", str(target)])
    assert status == 0
    printed = capsys.readouterr().out
    result = json.loads(target.read_text())
    assert set(result) == {"machine", "config", "sizes", "growth", "batched", "provenance"}
    assert result["config"]["quick"] is True
    assert result["machine"]["blas"] and all(lib["num_threads"] == 1 for lib in result["machine"]["blas"])
    assert list(result["sizes"]) == ["paper", "delay_dc10"]
    for name, row in result["sizes"].items():
        assert set(row) >= ROW_KEYS
        assert (row["M"], row["N"], row["d_f"], row["d_c"]) == SIZES[name]
        assert 0.0 <= row["max_abs_diff"] <= AGREEMENT_TOL
        assert all(row[f"{impl}_us_p50"] > 0.0 for impl in IMPLEMENTATIONS)
        assert row[f"{IMPLEMENTATIONS[0]}_us_p99"] >= row[f"{IMPLEMENTATIONS[0]}_us_p50"]
        assert name in printed
    assert (result["sizes"]["paper"]["n_state"], result["sizes"]["paper"]["n_meas"]) == (12, 13)
    assert (result["sizes"]["delay_dc10"]["n_state"], result["sizes"]["delay_dc10"]["n_meas"]) == (26, 27)
    assert result["growth"]["sizes"] == ["delay_dc10"]  # one delay row: nothing to fit
    assert result["growth"]["exponent"] == {}
    cases = result["batched"]["by_batch"]["3"]
    assert set(cases) == set(BATCH_CASES)
    for entry in cases.values():
        assert set(entry) >= BATCH_KEYS
        assert entry["max_abs_diff"] <= AGREEMENT_TOL
    assert cases["filter"]["covariances"] == 1  # trials on the paper's affine map share one


def test_bad_arguments_exit_2_and_write_nothing(tmp_path: Path) -> None:
    target = tmp_path / "bench.json"
    with pytest.raises(SystemExit) as exc:
        main(["--quick", "--sizes", "nope", "--json", str(target)])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["--batch-sizes", "0"])
    assert exc.value.code == 2
    assert main(["--quick", "--json", str(tmp_path / "missing" / "x.json")]) == 2
    assert not target.exists()


def test_agreement_check_sees_a_different_model() -> None:
    params = make_params("paper", 0)
    inputs = motion_stream(params, 30, np.random.default_rng(1))
    found = max_disagreement(params, inputs.feedback, inputs.command, 30)
    assert found["max_abs_diff"] <= AGREEMENT_TOL
    assert check_agreement(params, inputs.feedback, inputs.command, 30)["steps"] == 30
    other = default_params(params.synergy, feedback_variance=0.5)  # filterpy with another R
    found = max_disagreement(params, inputs.feedback, inputs.command, 30, filterpy_params=other)
    assert found["filterpy_vs_dense"] > 1e-6
    assert found["filter_vs_dense"] <= AGREEMENT_TOL


def test_inputs_follow_the_map_and_the_box() -> None:
    params = make_params("mpl", 3)
    rng = np.random.default_rng(2)
    motion = motion_stream(params, 400, rng, batch=2)
    assert motion.feedback.shape == (400, 2, 20) and motion.command.shape == (400, 2, 3)
    assert np.all(np.abs(motion.command).max(axis=0) > 0.5)  # it moves
    assert np.any(np.diff(np.sign(motion.command[:, 0, 0])) != 0)  # and reverses
    rest = rest_stream(params, 2000, rng)
    assert np.all(rest.command == 0.0)
    noise = rest.feedback - rest.feedback.mean(axis=0)
    assert np.allclose(noise.var(axis=0), 0.3, rtol=0.15)  # the filter's feedback variance


def test_growth_exponents_recover_a_power_law() -> None:
    sizes = {
        name: {"n_state": n, "filter_us_p50": 2.0 * n**1.5, "dense_us_p50": 3.0 * n**2}
        for name, n in zip(("a", "b", "c"), (10, 20, 40), strict=True)
    }
    growth = growth_exponents(sizes, ("a", "b", "c"))
    assert growth["n"] == [10, 20, 40]
    assert abs(growth["exponent"]["filter"] - 1.5) < 1e-12
    assert abs(growth["exponent"]["dense"] - 2.0) < 1e-12
    assert "filterpy" not in growth["exponent"]


def test_help_names_every_size_and_sshc_has_the_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert all(name in text for name in SIZES)
    if not any(e.name == "bench" for e in importlib.metadata.entry_points(group="sshc.commands")):
        pytest.skip("sshc is not installed with the benchmark's entry point")
    from sshc.cli.main import build_parser

    args = build_parser().parse_args(["bench", "--quick", "--sizes", "paper"])
    assert args.quick and args.sizes == ["paper"] and callable(args.func)
