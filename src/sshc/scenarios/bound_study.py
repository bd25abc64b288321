"""The SSHC against the best achievable: its push test on the ROC bound, and the frontier's bound.

- :func:`run_roc`: the analytic detection bound and two Bayes detectors for the ``along`` push,
  one told the push's direction (:mod:`sshc.scenarios.push_bound`), one told only that it moves
  one joint (:mod:`sshc.scenarios.push_bank`, what the rest model assumes), and the SSHC's push
  test (:mod:`sshc.scenarios.push_roc`) at its own threshold and over a sweep of it;
- :func:`bound_summary`: the SSHC's operating point alone, with the bound and both Bayes
  detectors' retained fractions at its false-alarm rate (what ``sshc reproduce`` reports);
- :func:`run_bound_frontier`: the drift-against-compliance frontier for the default SSHC (the rest
  model), the SSHC with the displacement test at rest, the paper's filter and inverse feedback
  over several seeds, and both Bayes detectors' curves.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc.controllers.sshc import SSHController
from sshc.controllers.variants import PUSH_TESTS, with_push_restart, with_threshold
from sshc.scenarios import paper
from sshc.scenarios.push_bank import bank_templates, bayes_bank_observer, whitened_push
from sshc.scenarios.push_bound import (
    ObserverRuns,
    at_false_alarm_rate,
    bayes_push_observer,
    detection_bound,
    push_snr,
)
from sshc.scenarios.push_roc import along_detections, rest_false_alarms
from sshc.scenarios.reproduce import ReproduceConfig, make_controllers, run_frontier
from sshc.synergy.linear import paper_synergy

__all__ = [
    "BANK_THRESHOLDS",
    "BAYES_THRESHOLDS",
    "REST_THRESHOLDS",
    "ROC_CONTROLLERS",
    "SSHC_THRESHOLDS",
    "bank_curve",
    "bayes_curve",
    "bound_summary",
    "roc_controller",
    "run_bound_frontier",
    "run_roc",
    "sshc_point",
]

#: CUSUM thresholds (nats) of the Bayes detector's curve.
BAYES_THRESHOLDS = tuple(float(x) for x in np.round(np.geomspace(2.5, 16.0, 15), 3))
#: CUSUM thresholds (nats) of the bank detector's curve (it fires more often at a threshold).
BANK_THRESHOLDS = tuple(float(x) for x in np.round(np.geomspace(2.5, 19.0, 15), 3))
#: Push-test thresholds (nats) of the SSHC's own curve.
SSHC_THRESHOLDS = (6.0, 9.0, 12.0, 16.0, 20.0, 25.0)
#: The rest model's CUSUM thresholds (nats) of its curve.
REST_THRESHOLDS = (8.0, 9.0, 10.0, 11.0, 11.5, 12.0, 13.0)
#: The controllers ``run_roc`` can place: the reproduction's SSHC (the rest model), and it with the
#: displacement test at rest in the rest model's place (the default before the rest model).
ROC_CONTROLLERS = ("sshc", "sshc_push")
_PUSH_START, _PUSH_STOP, _ALONG_STEPS = 50, 100, 200  # the along push, samples (1-2 s of 4 s)
_RETAIN = (_PUSH_STOP + 45, _PUSH_STOP + 55)  # 0.9-1.1 s after the release


def _along_geometry(noise_sd: float) -> tuple[float, int]:
    snr = push_snr(
        paper_synergy(), paper.push_direction_along(), paper.PUSH_SIZE, noise_sd, paper.HALF_CLOSED
    )
    return snr, _PUSH_STOP - _PUSH_START


def _observer_curve(
    observe: Callable[..., ObserverRuns],
    snr: float,
    *,
    trials: int,
    rest_minutes: float,
    rng: np.random.Generator,
    thresholds: Sequence[float],
) -> dict[str, Any]:
    """An observer's curve on the ``along`` push (``observe(thresholds, trials=, n_steps=, push=,
    seed=, retain_window=)``, its push of per-sample ``snr``): see :func:`bayes_curve`."""
    # Rests of 20 s each, as many as make up ``rest_minutes``.
    runs = max(round(rest_minutes * 3.0), 1)
    rest = observe(thresholds, trials=runs, n_steps=round(20.0 / paper.DT), push=None, seed=rng)
    pushes = observe(
        thresholds,
        trials=trials,
        n_steps=_ALONG_STEPS,
        push=(_PUSH_START, _PUSH_STOP),
        seed=rng,
        retain_window=_RETAIN,
    )
    hold = observe(thresholds, trials=max(trials // 4, 1), n_steps=500, push=None, seed=rng)
    fa = rest.false_alarms.sum(axis=1) / (runs / 3.0)
    # The push moves one finger: the RMS over the hand's three fingers is sqrt(1/3) of its own.
    drift = hold.drift_rms.mean(axis=1) * paper.PUSH_SIZE / np.sqrt(3.0)
    n = _PUSH_STOP - _PUSH_START
    return {
        "snr_per_sample": snr,
        "samples": n,
        "d_prime": snr * np.sqrt(n),
        "threshold": list(thresholds),
        "false_alarms_per_min": fa.tolist(),
        "detection": pushes.detected.mean(axis=1).tolist(),
        "retained_fraction": pushes.retained.mean(axis=1).tolist(),
        "drift_rms": drift.tolist(),
        "trials": trials,
        "rest_minutes": runs / 3.0,
    }


def bayes_curve(
    noise_sd: float,
    *,
    trials: int = 2000,
    rest_minutes: float = 200.0,
    seed: int = 0,
    thresholds: Sequence[float] = BAYES_THRESHOLDS,
) -> dict[str, Any]:
    """The Bayes detector told the push's size and direction, on the ``along`` push: per
    threshold, false alarms per minute (over ``rest_minutes`` of rest in 20 s runs), detection
    probability and mean retained fraction (``trials`` pushes) and the drift RMS of a 10 s hold
    (joint space, the paper's three fingers)."""
    snr, _ = _along_geometry(noise_sd)
    return _observer_curve(
        functools.partial(bayes_push_observer, snr),
        snr,
        trials=trials,
        rest_minutes=rest_minutes,
        rng=np.random.default_rng([seed, 30]),
        thresholds=thresholds,
    )


def bank_curve(
    noise_sd: float,
    *,
    trials: int = 2000,
    rest_minutes: float = 200.0,
    seed: int = 0,
    thresholds: Sequence[float] = BANK_THRESHOLDS,
) -> dict[str, Any]:
    """As :func:`bayes_curve` for the Bayes detector told the push's size and that it moves one
    joint, either way, but not which (:mod:`sshc.scenarios.push_bank`: the bank of the paper's
    hand's one-joint pushes at the push posture), on its own random stream."""
    g = paper_synergy()
    templates = bank_templates(g, paper.PUSH_SIZE, noise_sd, paper.HALF_CLOSED)
    truth = whitened_push(g, paper.push_direction_along(), paper.PUSH_SIZE, noise_sd, paper.HALF_CLOSED)
    curve = _observer_curve(
        functools.partial(bayes_bank_observer, templates, truth),
        float(np.linalg.norm(truth)),
        trials=trials,
        rest_minutes=rest_minutes,
        rng=np.random.default_rng([seed, 31]),
        thresholds=thresholds,
    )
    return curve | {"templates": int(templates.shape[0])}


def sshc_point(
    controller: SSHController, noise_sd: float, *, trials: int, seed: int, rest_s: float = 60.0
) -> dict[str, Any]:
    """The controller's push test: false alarms per minute over ``trials`` rests of ``rest_s``, and
    over ``trials`` along pushes its detection probability and per-trial retained fractions.
    ``false_alarms_per_min_upper``: with no false alarm, the rate's one-sided 95 % Poisson upper
    bound, ``3.0 / minutes`` (else the rate measured)."""
    counts = rest_false_alarms(controller, noise_sd, trials=trials, seed=seed, duration_s=rest_s)
    along = along_detections(controller, noise_sd, trials=trials, seed=seed)
    minutes = trials * rest_s / 60.0
    rate = float(counts.sum() / minutes)
    return {
        "false_alarms_per_min": rate,
        "false_alarms_per_min_upper": rate if counts.sum() > 0 else float(-np.log(0.05) / minutes),
        "false_alarms_per_min_trial_max": float(counts.max() * 60.0 / rest_s),
        "rest_minutes": minutes,
        "detection": float(along.detected.mean()),
        "retained_fraction": float(along.retained.mean()),
        "retained_fraction_sd": float(along.retained.std(ddof=1)) if trials > 1 else 0.0,
        "trials": trials,
    }


def _ratio(value: float, reference: float) -> float:
    return value / reference if np.isfinite(reference) and reference > 0 else float("nan")


def _against_bound(
    point: dict[str, Any], curve: dict[str, Any], snr: float, n: int, bank: dict[str, Any] | None = None
) -> dict[str, Any]:
    """``point`` with the bound's and each Bayes detector's detection and retained fraction at its
    false-alarm rate, and its retained fraction's ratio to each (``bayes``: told the direction;
    ``bank``: told only that one joint is pushed). With no false alarm measured, they are read at
    the rate's 95 % upper bound (``at_upper_rate``): what the detectors keep there is at least what
    they keep at the true rate, so the ratios are lower bounds."""
    rate = point["false_alarms_per_min"]
    upper = rate <= 0.0 and "false_alarms_per_min_upper" in point
    if upper:
        rate = point["false_alarms_per_min_upper"]
    out = dict(point)
    out["at_upper_rate"] = bool(upper)
    out["bound_detection"] = float(detection_bound(snr, n, rate, paper.DT))
    for key, ref in (("bayes", curve), ("bank", bank)):
        if ref is None:
            continue
        retained = at_false_alarm_rate(ref["false_alarms_per_min"], ref["retained_fraction"], rate)
        out[f"{key}_detection"] = at_false_alarm_rate(ref["false_alarms_per_min"], ref["detection"], rate)
        out[f"{key}_retained_fraction"] = retained
        out[f"retained_ratio_to_{key}"] = _ratio(point["retained_fraction"], retained)
    return out


def bound_summary(
    config: ReproduceConfig, *, bayes_trials: int = 1000, rest_s: float = 10.0
) -> dict[str, Any]:
    """The default SSHC's operating point (``config.trials`` pushes and rests of ``rest_s``)
    against the bound and the two Bayes detectors (told the direction; told only one joint)."""
    controller = make_controllers(config)["sshc"]
    if not isinstance(controller, SSHController):
        raise ValueError("bound_summary: the reproduction's 'sshc' is not an SSHController")
    settings: dict[str, Any] = {"trials": bayes_trials, "rest_minutes": 50.0, "seed": config.seed}
    curve = bayes_curve(config.noise_sd, thresholds=BAYES_THRESHOLDS[::2], **settings)
    bank = bank_curve(config.noise_sd, thresholds=BANK_THRESHOLDS[::2], **settings)
    snr, n = curve["snr_per_sample"], curve["samples"]
    point = sshc_point(controller, config.noise_sd, trials=config.trials, seed=config.seed, rest_s=rest_s)
    return {"sshc": _against_bound(point, curve, snr, n, bank), "bayes": curve, "bayes_bank": bank}


def roc_controller(config: ReproduceConfig, name: str = "sshc") -> SSHController:
    """The reproduction's SSHC (``"sshc"``, the rest model) or it with the displacement test at rest
    in the rest model's place (``"sshc_push"``)."""
    if name == "sshc_rest":
        raise ValueError(
            "controller: 'sshc_rest' is now the default, 'sshc' (the rest model); the displacement "
            "test at rest, the default before it, is 'sshc_push'"
        )
    if name not in ROC_CONTROLLERS:
        raise ValueError(f"controller: expected one of {ROC_CONTROLLERS}, got {name!r}")
    controller = make_controllers(config)["sshc"]
    if not isinstance(controller, SSHController):
        raise ValueError("run_roc: the reproduction's 'sshc' is not an SSHController")
    return with_push_restart(controller) if name == "sshc_push" else controller


def run_roc(
    config: ReproduceConfig,
    *,
    controller: str = "sshc",
    thresholds: Sequence[float] | None = None,
    rest_s: float = 60.0,
    bayes_trials: int = 4000,
    bayes_rest_minutes: float | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """The bound, the two Bayes detectors and the SSHC's push test (``controller``, one of
    :data:`ROC_CONTROLLERS`) at its own threshold and at ``thresholds`` (default
    :data:`SSHC_THRESHOLDS`, or :data:`REST_THRESHOLDS` for the rest model); ``config.trials``
    trials per point, false alarms over as many rests of ``rest_s``. The Bayes detectors' false
    alarms are counted over ``bayes_rest_minutes`` (200, or 1000 for the rest model, whose
    operating points lie at rates of a few alarms per 1000 minutes)."""
    ctl0 = roc_controller(config, controller)
    rest_model = "rest_hold" in ctl0.feature_names
    if thresholds is None:
        thresholds = REST_THRESHOLDS if rest_model else SSHC_THRESHOLDS
    if bayes_rest_minutes is None:
        bayes_rest_minutes = 1000.0 if rest_model else 200.0
    tick = ticker(progress, len(thresholds) + 3)
    settings: dict[str, Any] = {
        "trials": bayes_trials,
        "rest_minutes": bayes_rest_minutes,
        "seed": config.seed,
    }
    curve = bayes_curve(config.noise_sd, **settings)
    tick("bayes detector")
    bank = bank_curve(config.noise_sd, **settings)
    tick("bank detector")
    snr, n = curve["snr_per_sample"], curve["samples"]
    point = sshc_point(ctl0, config.noise_sd, trials=config.trials, seed=config.seed, rest_s=rest_s)
    own = _against_bound(point, curve, snr, n, bank)
    own["threshold"] = [getattr(f, "threshold", None) for f in ctl0.features if f.name in PUSH_TESTS]
    own["controller"] = controller
    tick(controller)
    sweep = []
    for h in thresholds:
        ctl = with_threshold(ctl0, h)
        point = sshc_point(ctl, config.noise_sd, trials=config.trials, seed=config.seed, rest_s=rest_s)
        sweep.append({"threshold": float(h)} | _against_bound(point, curve, snr, n, bank))
        tick(f"sshc threshold {h:g}")
    rates = np.geomspace(0.01, 20.0, 40)
    return {
        "bound": {
            "false_alarms_per_min": rates.tolist(),
            "detection": detection_bound(snr, n, rates, paper.DT).tolist(),
        },
        "bayes": curve,
        "bayes_bank": bank,
        "sshc": own,
        "sshc_sweep": sweep,
        "config": {
            "seed": config.seed,
            "trials": config.trials,
            "noise_sd": config.noise_sd,
            "controller": controller,
            "rest_s": rest_s,
        },
    }


def _paper_filter(config: ReproduceConfig) -> ReproduceConfig:
    return dataclasses.replace(
        config, fault_handling=False, stall_restart=False, push_restart=False, rest_hold=False
    )


def run_bound_frontier(
    config: ReproduceConfig,
    seeds: Sequence[int] = (0, 1, 2),
    *,
    bayes_trials: int = 2000,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """The frontier (:func:`~sshc.scenarios.reproduce.run_frontier`, ``config.trials`` trials per
    point) at each of ``seeds`` for the default SSHC (the rest model, its push test's threshold
    swept), the SSHC with the displacement test at rest (``sshc_push``, its ``Q_p`` swept) and the
    paper's filter (``features=()``), with inverse feedback and the Bayes detector's curve
    (retained fraction against drift), and the bank detector's (told one joint is pushed, not
    which)."""
    tick = ticker(progress, 3 * len(seeds) + 1)
    runs: dict[str, list[dict[str, Any]]] = {
        "sshc": [],
        "sshc_push": [],
        "paper_filter": [],
        "inverse_feedback": [],
    }
    for seed in seeds:
        base = dataclasses.replace(config, seed=seed)
        default = run_frontier(base)
        runs["sshc"].append(default["sshc"])
        runs["inverse_feedback"].append(default["inverse_feedback"])
        tick(f"default seed {seed}")
        runs["paper_filter"].append(run_frontier(_paper_filter(base))["sshc"])
        tick(f"paper filter seed {seed}")
        pushed = dataclasses.replace(base, push_restart=True, rest_hold=False)
        runs["sshc_push"].append(run_frontier(pushed)["sshc"])
        tick(f"displacement test seed {seed}")
    out: dict[str, Any] = {}
    for name, curves in runs.items():
        ret = np.array([c["retained_fraction"] for c in curves])
        drift = np.array([c["drift_rms"] for c in curves])
        knob = next(k for k in curves[0] if k not in ("retained_fraction", "drift_rms"))
        out[name] = {
            knob: curves[0][knob],
            "retained_fraction": ret.mean(axis=0).tolist(),
            "retained_fraction_range": [ret.min(axis=0).tolist(), ret.max(axis=0).tolist()],
            "drift_rms": drift.mean(axis=0).tolist(),
            "drift_rms_range": [drift.min(axis=0).tolist(), drift.max(axis=0).tolist()],
            "per_seed": curves,
        }
    out["bayes"] = bayes_curve(config.noise_sd, trials=bayes_trials, seed=config.seed)
    out["bayes_bank"] = bank_curve(config.noise_sd, trials=bayes_trials, seed=config.seed)
    tick("bayes detectors")
    out["config"] = {"seeds": list(seeds), "trials": config.trials, "noise_sd": config.noise_sd}
    return out
