"""Sweeps: the spec and its one-line errors, cell keys, resuming, serial == Dask bit for bit, Pareto."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from sshc.cli.main import main
from sshc.config import ControllerConfig
from sshc.tuning.cells import make_cell, make_cells
from sshc.tuning.drivers import run_serial
from sshc.tuning.measures import measure_values, parse_constraint, parse_measure, parse_objective, score
from sshc.tuning.pareto import pareto_front
from sshc.tuning.settings import apply_settings
from sshc.tuning.spec import design_points, read_sweep_spec

pytest.importorskip("pyarrow")

SPEC = """
hand = "paper"
scenarios = ["along", "free"]
seeds = "0-1"

[axes]
"filter.q_p_scale" = { low = 1e-5, high = 1e-3, log = true, num = 2 }
"push_restart.enabled" = { values = [true, false] }
"""


def _spec(tmp_path: Path, text: str = SPEC) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _bits(store, cells) -> dict[str, tuple[list[str], list[int], np.ndarray]]:  # type: ignore[no-untyped-def]
    """Per cell: metric names, seeds and the values' bits."""
    out = {}
    for cell in cells:
        t = store.read([cell]).to_pydict()
        out[cell.key] = (t["metric"], t["seed"], np.asarray(t["value"], dtype=np.float64).view(np.int64))
    return out


def test_grid_design_is_the_product_of_the_levels(tmp_path: Path) -> None:
    spec = read_sweep_spec(_spec(tmp_path))
    points = design_points(spec)
    assert points == [
        (("filter.q_p_scale", q), ("push_restart.enabled", e))
        for q, e in itertools.product((1e-5, 1e-3), (True, False))
    ]
    assert len(make_cells(spec)) == len(points) * 2


@pytest.mark.parametrize("kind", ["random", "sobol"])
def test_sampled_designs_are_seeded_inside_the_box_and_start_at_the_base(tmp_path: Path, kind: str) -> None:
    text = f"""
hand = "paper"
scenarios = ["free"]
seeds = [3, 5]
[design]
kind = "{kind}"
samples = 12
seed = 4
[axes]
"filter.q_v" = {{ low = 1e-3, high = 1.0, log = true }}
"rest_hold.noise_samples" = {{ low = 20, high = 100 }}
"""
    spec = read_sweep_spec(_spec(tmp_path, text))
    points = design_points(spec)
    assert points == design_points(read_sweep_spec(_spec(tmp_path, text)))
    assert points[0] == (("filter.q_v", 0.01), ("rest_hold.noise_samples", 50))  # the defaults
    assert len(points) == 13
    for (_, q_v), (_, n) in points[1:]:
        assert 1e-3 <= q_v <= 1.0 and isinstance(n, int) and 20 <= n <= 100
    other = read_sweep_spec(_spec(tmp_path, text.replace("seed = 4", "seed = 5")))
    assert design_points(other)[1:] != points[1:]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('hand = "paper"', 'hand = "robot"'), "hand: unknown hand 'robot'"),
        (('["along", "free"]', '["along", "lift"]'), "scenarios: the paper hand has no scenario 'lift'"),
        (('seeds = "0-1"', 'seeds = "3-1"'), "seeds: expected 0 <= A <= B"),
        (('seeds = "0-1"', "seeds = [1, 1]"), "seeds: seeds must be distinct"),
        (('"filter.q_p_scale"', '"filter.q_p"'), "axes: filter.q_p: unknown setting"),
        (("num = 2", "num = 0"), "axes.filter.q_p_scale.num: a grid needs num >= 1"),
        (("low = 1e-5", "low = -1e-5"), "axes.filter.q_p_scale.log: expected true or false"),
        (
            ("values = [true, false]", "values = [1, 2]"),
            "axes.push_restart.enabled.values: push_restart.enabled: ",
        ),
        (("hand =", "colour = 1\nhand ="), "colour: unknown key"),
        (("[axes]", '[design]\nkind = "lattice"\n[axes]'), "design.kind: expected one of"),
        (("[axes]", '[pareto]\nmeasures = ["drift", "compliance"]\n[axes]'), "needs scenario 'hold_noise'"),
        (('hand = "paper"', 'hand = "paper'), "not valid TOML"),
    ],
)
def test_a_bad_spec_is_one_line_naming_the_key(
    tmp_path: Path, change: tuple[str, str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _spec(tmp_path, SPEC.replace(*change))
    with pytest.raises(ValueError, match=message):
        read_sweep_spec(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--serial", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sshc sweep: {path}: ") and err.count("\n") == 1


def test_settings_set_the_configuration_file_keys() -> None:
    config = apply_settings(
        ControllerConfig(),
        [
            ("rest_hold.enabled", False),
            ("rest_hold.threshold", 20),
            ("fault_handling.gating.joint_threshold", 3),
        ],
    )
    assert config.rest_hold is None  # switched off last, whatever was set on it
    assert config.fault_handling is not None and config.fault_handling.gating is not None
    assert config.fault_handling.gating.joint_threshold == 3.0
    with pytest.raises(ValueError, match=r"adaptive_noise.gain: \[adaptive_noise\] is off"):
        apply_settings(ControllerConfig(), [("adaptive_noise.gain", 10.0)])
    with pytest.raises(ValueError, match=r"rest_hold.threshold = -1\.0: threshold"):
        apply_settings(ControllerConfig(), [("rest_hold.threshold", -1)])
    with pytest.raises(ValueError, match=r"push_restart.threshold: \[push_restart\] is off"):
        apply_settings(ControllerConfig(), [("push_restart.threshold", 20)])


def test_cell_keys_address_the_content() -> None:
    config = ControllerConfig()
    a = make_cell("paper", "free", (0, 1), 0.5, config)
    assert a.key == make_cell("paper", "free", (0, 1), 0.5, ControllerConfig()).key
    changed = apply_settings(config, [("filter.q_v", 0.02)])
    others = [
        make_cell("paper", "free", (0, 2), 0.5, config),
        make_cell("paper", "along", (0, 1), 0.5, config),
        make_cell("paper", "free", (0, 1), 0.4, config),
        make_cell("paper", "free", (0, 1), 0.5, changed),
        make_cell("mpl", "release", (0, 1), 0.5, config),
    ]
    assert len({a.key, *(c.key for c in others)}) == 1 + len(others)
    assert a.point == others[0].point != others[3].point


def test_an_interrupted_sweep_resumes_on_dask_and_equals_the_serial_run(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    from sshc.tuning.drivers import run_dask
    from sshc.tuning.store import ResultStore

    cells = make_cells(read_sweep_spec(_spec(tmp_path)))
    assert len(cells) == 8
    serial = ResultStore(tmp_path / "serial")
    assert run_serial(cells, serial).ran == 8

    store = ResultStore(tmp_path / "resumed")
    k = 3

    def stop(done: int, total: int, label: str) -> None:
        if done == k:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_serial(cells, store, progress=stop)
    first = {p.name: (p.stat().st_mtime_ns, p.stat().st_ino) for p in store.cells.glob("*.parquet")}
    assert len(first) == k
    (store.cells / f".{cells[-1].key}.x.tmp").write_bytes(b"half a file")  # a killed write
    store = ResultStore(tmp_path / "resumed")  # reopening clears it
    assert not list(store.cells.glob(".*.tmp"))
    run = run_dask(cells, store, workers=2, processes=False)
    assert (run.ran, run.skipped) == (len(cells) - k, k)
    assert {
        p.name: (p.stat().st_mtime_ns, p.stat().st_ino) for p in store.cells.glob("*.parquet")
    }.items() >= (first.items())
    assert run_dask(cells, store, workers=1, processes=False).ran == 0
    got, want = _bits(store, cells), _bits(serial, cells)
    for key in want:
        assert got[key][:2] == want[key][:2]
        np.testing.assert_array_equal(got[key][2], want[key][2])


def test_the_tidy_table_has_one_row_per_cell_seed_and_metric(tmp_path: Path) -> None:
    from sshc.tuning.store import FIXED_COLUMNS, ResultStore

    spec = read_sweep_spec(_spec(tmp_path))
    cells = [c for c in make_cells(spec) if c.scenario == "along"][:2]
    store = ResultStore(tmp_path / "out")
    run_serial(cells, store)
    table = store.read(cells)
    names = table.column_names
    assert tuple(names[: len(FIXED_COLUMNS)]) == FIXED_COLUMNS
    assert {"filter.q_p_scale", "push_restart.enabled", "noise_sd", "version", "utc_time", "seconds"} <= set(
        names
    )
    rows = table.to_pydict()
    keys = list(zip(rows["cell"], rows["seed"], rows["metric"], strict=True))
    assert len(keys) == len(set(keys))
    assert set(rows["seed"]) == {0, 1} and set(rows["scenario"]) == {"along"}
    values = measure_values(table, [parse_measure("compliance", "paper")])
    for cell in cells:
        mine = [
            v
            for c, m, v in zip(rows["cell"], rows["metric"], rows["value"], strict=True)
            if c == cell.key and m == "retained_fraction"
        ]
        assert values[cell.point]["compliance"] == pytest.approx(np.mean(mine), rel=1e-15)


def test_pareto_front_of_hand_made_points() -> None:
    points = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (2.0, 3.0), (5.0, 1.0), (np.inf, 0.5)]
    assert pareto_front(points, [False, False]) == [0, 1, 3, 4, 6]
    # Larger-is-better on the second measure: (1, 5) beats every other point.
    assert pareto_front(points, [False, True]) == [0]
    rng = np.random.default_rng(0)
    cloud = rng.integers(0, 6, size=(40, 3)).astype(float)
    front = set(pareto_front(cloud, [False, True, False]))
    cost = cloud * np.array([1, -1, 1])
    for i in range(len(cloud)):  # the definition, point by point
        beaten = any(np.all(cost[j] <= cost[i]) and np.any(cost[j] < cost[i]) for j in range(len(cloud)))
        assert (i in front) == (not beaten)
    assert pareto_front([], [False, False]) == []
    with pytest.raises(ValueError, match="NaN"):
        pareto_front([(np.nan, 1.0)], [False, False])


def test_measures_objective_and_constraints() -> None:
    m = parse_measure("release_p95", "paper")
    assert (m.scenario, m.metric, m.stat) == ("release", "latency_s", "p95")
    # 20 trials, one never released: the p95 order statistic is the worst finite one, the worst inf.
    table = {
        "point": ["a"] * 20,
        "scenario": ["release"] * 20,
        "metric": ["latency_s"] * 20,
        "value": [*np.arange(1.0, 20.0), np.nan],
    }
    worst = parse_measure("release.latency_s:worst", "paper")
    values = measure_values(table, [m, worst])["a"]
    assert values == {"release_p95": 19.0, "release.latency_s:worst": np.inf}
    objective = parse_objective("release_p95=2,compliance", "paper")
    ref = {"release_p95": 0.5, "compliance": 0.8}
    assert score(ref, ref, objective) == pytest.approx(2.0 - 1.0)
    assert score({"release_p95": 0.25, "compliance": 0.8}, ref, objective) == pytest.approx(1.0 - 1.0)
    c = parse_constraint("release_p95 <= 0.25", "paper")
    assert c.holds(0.25) and not c.holds(0.26) and not c.holds(np.nan)
    for bad, message in (
        ("release_p95=0", "must be > 0"),
        ("lift.x", "no scenario 'lift'"),
        ("drift:p99", "statistic"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_objective(bad, "paper")
    with pytest.raises(ValueError, match="expected MEASURE<=X"):
        parse_constraint("release_p95 = 0.2", "paper")


def test_cli_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _spec(tmp_path)
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    assert main(["sweep", str(path), "--out", str(blocker), "--serial", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "cannot create the results folder" in err and err.count("\n") == 1
    pytest.importorskip("dask.distributed")
    import sshc.tuning.drivers as drivers

    monkeypatch.setattr(drivers, "CONNECT_TIMEOUT", "0.5s")
    args = ["sweep", str(path), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9", "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("sshc sweep: --scheduler tcp://127.0.0.1:9: cannot reach the Dask scheduler") and (
        err.count("\n") == 1
    )


def test_import_sshc_does_not_import_dask() -> None:
    import subprocess
    import sys

    code = (
        "import sys, sshc, sshc.tuning, sshc.cli.main; print('dask' in sys.modules, 'pyarrow' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
