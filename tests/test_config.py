"""The controller configuration file: round trip, one-line errors naming the key, every command."""

from __future__ import annotations

from pathlib import Path

import pytest

from sshc.cli.main import main
from sshc.config import ControllerConfig, read_controller_config, write_controller_config
from sshc.features import FaultHandling, Gating, PushRestart, RestHold
from sshc.scenarios.evaluate import EvaluateConfig
from sshc.scenarios.reproduce import ReproduceConfig, make_controllers


def test_a_written_configuration_reads_back_equal(tmp_path: Path) -> None:
    default = ControllerConfig()
    changed = ControllerConfig(
        fault_handling=FaultHandling(gating=Gating(readmit_after=5, block=True), stuck_samples=25),
        push_restart=PushRestart(threshold=14.0),
        rest_hold=None,
        stall_restart=None,
    )
    for config in (default, changed):
        path = tmp_path / "c.toml"
        write_controller_config(config, path)
        assert read_controller_config(path) == config
    assert [f.name for f in changed.features()] == ["fault_handling", "push_restart"]
    assert [f.name for f in default.features()] == ["fault_handling", "stall_restart", "rest_hold"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[filter]\nq_p = 1\n", "filter.q_p: unknown key"),
        ("[filter]\nq_v = 'a'\n", "filter.q_v: expected float"),
        ("[filter]\ntransition = 'sideways'\n", "filter: transition"),
        ("[push_restart]\nthreshold = -1.0\n", "push_restart: threshold"),
        ("[fault_handling]\nenabled = 1\n", "fault_handling.enabled"),
        ("[fault_handling.gating]\nreadmit_after = 0\n", "fault_handling.gating: readmit_after"),
        ("[surprise]\n", "unknown table \\[surprise\\]"),
        ("[filter]\nr_f = -0.1\n", "filter.r_f: variances must be finite and > 0"),
        ("[filter]\nr_f = []\n", "filter.r_f: expected a variance or a list"),
        ("[filter]\nr_f = [0.1, 'a']\n", "filter.r_f: expected positive numbers"),
        ("[filter\n", "not valid TOML"),
    ],
)
def test_every_mistake_is_one_line_naming_the_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as err:
        read_controller_config(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_the_study_runs_the_configured_controller(tmp_path: Path) -> None:
    config = ControllerConfig(push_restart=PushRestart(threshold=14.0), rest_hold=None, stall_restart=None)
    study = ReproduceConfig(trials=1, **config.study_settings())
    sshc = make_controllers(study)["sshc"]
    assert [f.name for f in sshc.features] == ["fault_handling", "push_restart"]  # type: ignore[attr-defined]
    assert study.as_dict()["features"]["sshc"]["push_restart"]["threshold"] == 14.0


def test_the_studies_run_the_rest_model_a_file_sets() -> None:
    config = ControllerConfig(rest_hold=RestHold(threshold=13.0))
    assert config.changed() == ("rest_hold",)
    config.check_applies("sshc reproduce", ControllerConfig.STUDY_APPLIES)
    study = ReproduceConfig(trials=1, **config.study_settings())
    sshc = make_controllers(study)["sshc"]
    assert [f.name for f in sshc.features] == ["fault_handling", "stall_restart", "rest_hold"]  # type: ignore[attr-defined]
    assert study.as_dict()["features"]["sshc"]["rest_hold"]["threshold"] == 13.0
    hands = EvaluateConfig(trials=1, **config.study_settings())
    assert hands.as_dict()["features"]["sshc"]["rest_hold"]["threshold"] == 13.0
    assert list(hands.as_dict()["features"]["sshc"]) == ["fault_handling", "stall_restart", "rest_hold"]
    with pytest.raises(ValueError, match="rest_hold: must be True, False or RestHold"):
        ReproduceConfig(rest_hold=1)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("command", "text", "named"),
    [
        ("faults", "[push_restart]\nthreshold = 14.0\n", "push_restart"),
        ("faults", "[filter]\nq_v = 0.5\n", "filter.q_v"),
        ("evaluate", "[filter]\ntransition = 'paper'\n", "filter.transition"),
        ("reproduce", "[adaptive_noise]\nenabled = true\n", "adaptive_noise"),
    ],
)
def test_a_study_refuses_a_setting_it_would_not_apply(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, text: str, named: str
) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main([command, "--config", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"does not apply {named}" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_commands_take_the_file_and_refuse_a_bad_one_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "c.toml"
    assert main(["config", "--write", str(path)]) == 0
    assert main(["config", "--check", str(path)]) == 0
    assert "fault_handling, stall_restart, rest_hold" in capsys.readouterr().out
    path.write_text("[filter]\nd_c = 5\n")
    out = tmp_path / "out"
    assert main(["reproduce", "--config", str(path), "--out", str(out), "--trials", "1", "--quiet"]) == 2
    assert "d_c" in capsys.readouterr().err and not out.exists()
    for command in ("reproduce", "evaluate", "faults", "sim"):
        with pytest.raises(SystemExit) as exc:
            main([command, "--config", str(tmp_path / "missing.toml")])
        assert exc.value.code == 2


def test_the_runtime_builds_the_configured_controller(tmp_path: Path) -> None:
    import dataclasses

    from sshc.runtime.config import ControllerSection, RuntimeConfig, build_controller
    from sshc.synergy.linear import paper_synergy

    path = tmp_path / "c.toml"
    write_controller_config(ControllerConfig(rest_hold=None), path)
    runtime = dataclasses.replace(
        RuntimeConfig(), controller=ControllerSection(config=str(path), watchdog_s=0.2)
    )
    ctl = build_controller(runtime, paper_synergy())
    assert [f.name for f in ctl.features] == ["fault_handling", "stall_restart"]
    assert ctl.features[0].watchdog_s == 0.2  # the runtime's own watchdog


def test_the_feedback_variance_of_a_file_is_optional_and_used_when_set(tmp_path: Path) -> None:
    import numpy as np

    from sshc.config import FilterSettings
    from sshc.estimation.defaults import default_params
    from sshc.synergy.linear import paper_synergy

    g = paper_synergy()
    # unset: the command's variance, the same params as before the key existed
    today = default_params(g, feedback_variance=0.2)
    unset = ControllerConfig().params(g, feedback_variance=0.2)
    for name in ("q_p", "q_v", "r_f", "r_c"):
        assert np.array_equal(getattr(unset, name), getattr(today, name))
    for r_f in (0.04, (0.03, 0.04, 0.05)):
        config = ControllerConfig(filter=FilterSettings(r_f=r_f))
        path = tmp_path / "c.toml"
        write_controller_config(config, path)
        assert read_controller_config(path) == config
        params = config.params(g, feedback_variance=0.2)
        np.testing.assert_array_equal(np.diag(params.r_f), np.broadcast_to(r_f, (3,)))
        # q_p_scale relative to the file's variance (the mean of a list)
        expected = default_params(g, feedback_variance=float(np.mean(r_f)))
        np.testing.assert_array_equal(params.q_p, expected.q_p)
    wrong = ControllerConfig(filter=FilterSettings(r_f=(0.1, 0.2)))
    with pytest.raises(ValueError, match=r"filter\.r_f: 2 variances, the map has 3 joints"):
        wrong.params(g, feedback_variance=0.2)
    with pytest.raises(ValueError, match=r"filter\.r_f: this study sets"):
        wrong.study_settings()
