"""The paper's experiment end to end: every scenario, every controller, several seeded trials.

Computation only: figures live in :mod:`sshc.plotting`, files and printing in :mod:`sshc.cli`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import partial
from typing import cast

import numpy as np

from sshc._progress import ProgressFn, ticker
from sshc._validate import as_nonnegative_int, as_positive
from sshc.controllers.base import Controller
from sshc.controllers.sshc import SSHController, describe_features, feature_set
from sshc.controllers.variants import with_threshold
from sshc.estimation.defaults import (
    DEFAULT_ADAPTIVE_Q_P_SCALE,
    DEFAULT_Q_P_SCALE,
    DEFAULT_Q_V,
    DEFAULT_R_C,
    default_params,
)
from sshc.estimation.model import TRANSITIONS, SSHCParams, Transition
from sshc.features import FaultHandling, PushRestart, RestHold, StallRestart
from sshc.features.base import Feature
from sshc.features.sets import check_feature_switches
from sshc.plants.kinematic import KinematicHand, paper_hand
from sshc.scenarios import paper
from sshc.scenarios.bayes_observer import BayesContactObserver
from sshc.scenarios.oracle import ContactOracle
from sshc.scenarios.pushes import manifold_normal
from sshc.scenarios.simulate import Trajectory, simulate
from sshc.scenarios.study import CONTROLLERS, make_controller, metrics_table, release_trial_set, renamed
from sshc.scenarios.trials import run_paired_push_trials, run_trials, summarise, trial_seeds
from sshc.synergy.linear import LinearSynergy, paper_synergy

__all__ = [
    "CONTROLLERS",
    "ReproduceConfig",
    "fig5_trajectories",
    "make_controllers",
    "observer_release",
    "oracle_release",
    "pareto_front",
    "run_frontier",
    "run_scenarios",
]

SCENARIO_IDS = {"fig5": 1, "release": 2, "along": 3, "off": 4, "hold_noise": 5, "free": 6, "frontier": 7}


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of one reproduction; all of them go into ``metrics.json``.

    ``noise_sd`` is the plant's feedback noise standard deviation (default ``sqrt(0.3)``: the
    paper's ``N(0, 0.3)`` read as a variance); the SSHC's ``R_f`` is its square.
    ``stall_restart``: both SSHCs keep the stall posteriors of :mod:`sshc.features.stall` and
    restart from them when the command reverses; ``rest_hold``: they hold a resting hand with the
    rest model (:mod:`sshc.features.rest`; on); ``push_restart``: they test at rest whether the
    hand was moved (:mod:`sshc.features.push`) and restart where it went (off: the default before
    the rest model).
    """

    seed: int = 0
    trials: int = 5
    noise_sd: float = float(np.sqrt(0.3))
    transition: Transition = "shift"
    q_p_scale: float = DEFAULT_Q_P_SCALE
    adaptive_q_p_scale: float = DEFAULT_ADAPTIVE_Q_P_SCALE
    q_v: float = DEFAULT_Q_V
    r_c: float = DEFAULT_R_C
    inverse_cutoff_hz: float = 1.0
    fault_handling: bool | FaultHandling = True
    stall_restart: bool | StallRestart = True
    push_restart: bool | PushRestart = False
    rest_hold: bool | RestHold = True

    def __post_init__(self) -> None:
        as_nonnegative_int("seed", self.seed)
        if as_nonnegative_int("trials", self.trials) < 1:
            raise ValueError("trials: must be >= 1")
        if not np.isfinite(self.noise_sd) or self.noise_sd <= 0:
            raise ValueError(f"noise_sd: must be a finite number > 0, got {self.noise_sd!r}")
        if self.transition not in TRANSITIONS:
            raise ValueError(f"transition: must be one of {TRANSITIONS}, got {self.transition!r}")
        for name in ("q_p_scale", "adaptive_q_p_scale", "q_v", "r_c", "inverse_cutoff_hz"):
            as_positive(name, getattr(self, name))
        check_feature_switches(self)

    def as_dict(self) -> dict[str, object]:
        """The settings, and the features each SSHC ran with (names and settings)."""
        out = asdict(self)
        out["features"] = {
            name: describe_features(ctl.features)  # type: ignore[attr-defined]
            for name, ctl in make_controllers(self).items()
            if name.startswith("sshc")
        }
        return out


def make_controllers(
    config: ReproduceConfig,
    synergy: LinearSynergy | None = None,
    *,
    q_p_scale: float | None = None,
    adaptive_q_p_scale: float | None = None,
    cutoff_hz: float | None = None,
) -> dict[str, Controller]:
    """The SSHC (fixed ``Q`` as in the paper, and with adaptive ``Q_p``; both with the stall and
    push restarts unless ``config.stall_restart`` / ``config.push_restart`` is False) and both
    baselines for ``synergy`` (the paper's map by default), in the order of :data:`CONTROLLERS`."""
    g = synergy if synergy is not None else paper_synergy()
    scales = {
        False: config.q_p_scale if q_p_scale is None else q_p_scale,
        True: config.adaptive_q_p_scale if adaptive_q_p_scale is None else adaptive_q_p_scale,
    }

    def params(adaptive: bool) -> SSHCParams:
        return default_params(
            g,
            feedback_variance=config.noise_sd**2,
            q_p_scale=scales[adaptive],
            q_v=config.q_v,
            r_c=config.r_c,
            transition=config.transition,
        )

    def features(adaptive: bool) -> tuple[Feature, ...]:
        return feature_set(
            faults=config.fault_handling,
            stall=config.stall_restart,
            push=config.push_restart,
            rest=config.rest_hold,
            adaptive=adaptive,
        )

    cutoff = config.inverse_cutoff_hz if cutoff_hz is None else cutoff_hz
    return {
        name: make_controller(name, g, params=params, features=features, cutoff_hz=cutoff)
        for name in CONTROLLERS
    }


def _seeds(config: ReproduceConfig, scenario: str, variant: int = 0) -> list[list[int]]:
    # One independent stream per (seed, scenario, variant, trial), shared by all controllers.
    return trial_seeds(config.seed, SCENARIO_IDS[scenario], config.trials, variant)


def _latency_metric(traj: Trajectory, hold_s: float) -> dict[str, float]:
    return {
        f"latency_s_T{hold_s:g}": paper.release_latency(traj, hold_s),
        f"off_object_T{hold_s:g}": paper.released_before_reversal(traj, hold_s),
    }


def _release_metrics(
    config: ReproduceConfig, controller: Controller, plant: KinematicHand
) -> dict[str, float]:
    """``latency_s_T{T}`` (mean and sd over trials) for every hold time T, and ``latency_s``, the
    worst (NaN if a trial never released: :func:`~sshc.scenarios.trials.worst_of`);
    ``off_object_T{T}``, the fraction of trials whose index finger had left the object before the
    reversal (:func:`~sshc.scenarios.paper.released_before_reversal`)."""
    return release_trial_set(
        controller,
        plant,
        paper.RELEASE_HOLD_TIMES,
        paper.release,
        _latency_metric,
        lambda i: _seeds(config, "release", i),
    )


def _scenario_metrics(config: ReproduceConfig, controller: Controller) -> dict[str, dict[str, float]]:
    g = controller.synergy
    plant = paper_hand(noise_sd=config.noise_sd)
    quiet = paper_hand(noise_sd=0.0)
    out: dict[str, dict[str, float]] = {}
    out["fig5"] = summarise(
        run_trials(controller, plant, paper.fig5(), paper.fig5_metrics, _seeds(config, "fig5"))
    )

    out["release"] = _release_metrics(config, controller, plant)

    along, d_along = paper.along(), paper.push_direction_along()
    noisy = summarise(run_paired_push_trials(controller, plant, along, d_along, _seeds(config, "along")))
    # Noise-free every trial is the same run: one is enough.
    clean = summarise(
        run_paired_push_trials(controller, quiet, along, d_along, _seeds(config, "along", 1)[:1])
    )
    out["along"] = renamed(noisy, {"fraction": "retained_fraction"}) | {
        "retained_fraction_noise_free": clean["fraction"]
    }
    off, normal = paper.off(g), manifold_normal(g, paper.HALF_CLOSED)
    out["off"] = renamed(
        summarise(run_paired_push_trials(controller, plant, off, normal, _seeds(config, "off"))),
        {"fraction": "residual_fraction", "return_time_s": "return_time_s"},
    )
    hold_metric = partial(paper.hold_noise_metrics, g=g)
    out["hold_noise"] = summarise(
        run_trials(controller, plant, paper.hold_noise(), hold_metric, _seeds(config, "hold_noise"))
    )
    free_metric = partial(paper.free_metrics, g=g)
    out["free"] = summarise(run_trials(controller, plant, paper.free(), free_metric, _seeds(config, "free")))
    return out


def run_scenarios(
    config: ReproduceConfig, progress: ProgressFn | None = None
) -> dict[str, dict[str, dict[str, float]]]:
    """``{SCENARIO: {CONTROLLER: {METRIC: value}}}`` for scenarios 1-6, mean and ``_sd`` over trials.

    ``progress(done, total, label)`` is called after each controller and reference (none by default).
    """
    tick = ticker(progress, len(CONTROLLERS) + 2)
    per_controller = {}
    for name, ctl in make_controllers(config).items():
        per_controller[name] = _scenario_metrics(config, ctl)
        tick(name)
    out = metrics_table(per_controller)
    out["release"]["contact_oracle"] = oracle_release(config)
    tick("contact_oracle")
    out["release"]["bayes_observer"] = observer_release(config)
    tick("bayes_observer")
    return out


def oracle_release(config: ReproduceConfig) -> dict[str, float]:
    """``release`` for :class:`~sshc.scenarios.oracle.ContactOracle` (the integrator told that the
    index finger's object stops ``p1`` at 0.9): the latency the plant leaves a perfect estimator."""
    g = paper_synergy()
    contact_p1 = 1.0 - float(paper.OBJECT_LIMITS[1])  # the index finger is 1 - p1
    oracle = ContactOracle(g, np.zeros(2), np.array([1.0, 0.0]), contact_p1, dt=paper.DT)
    return _release_metrics(config, oracle, paper_hand(noise_sd=config.noise_sd))


def observer_release(config: ReproduceConfig) -> dict[str, float]:
    """``release`` for :class:`~sshc.scenarios.bayes_observer.BayesContactObserver`: told the plant
    and that an object will stop index and thumb together somewhere along ``p1`` (uniform prior
    over the box), not where; the latency reachable by finding the object from the feedback."""
    plant = paper_hand(noise_sd=config.noise_sd)
    observer = BayesContactObserver(
        paper_synergy(),
        np.zeros(2),
        np.array([1.0, 0.0]),
        stopped_joints=(1, 2),
        closing_direction=plant.closing_direction,
        noise_sd=config.noise_sd,
        grid=np.linspace(0.0, 1.0, 1001),
        dt=paper.DT,
    )
    return _release_metrics(config, observer, plant)


FRONTIER_Q_P_SCALES = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3)
FRONTIER_ADAPTIVE_Q_P_SCALES = (3e-6, 1e-5, 3e-5, 1e-4, 3e-4)
FRONTIER_CUTOFFS_HZ = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
#: An SSHC with the rest model is swept over its push test's threshold (nats), its compliance knob:
#: at rest ``Q_p`` moves nothing. The default's 11.75 among them.
FRONTIER_REST_THRESHOLDS = (6.0, 7.0, 8.0, 9.0, 10.0, 11.75, 13.0)


def _frontier_point(config: ReproduceConfig, controller: Controller) -> tuple[float, float]:
    plant = paper_hand(noise_sd=config.noise_sd)
    pushes = run_paired_push_trials(
        controller, plant, paper.along(), paper.push_direction_along(), _seeds(config, "frontier")
    )
    holds = run_trials(
        controller,
        plant,
        paper.hold_noise(),
        partial(paper.hold_noise_metrics, g=controller.synergy),
        _seeds(config, "frontier", 1),
    )
    return summarise(pushes)["fraction"], summarise(holds)["drift_rms"]


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The ``(retained_fraction, drift_rms)`` points no other point beats on both (at least as much
    retained at no more drift, better in one), sorted by retained fraction.

    A knob setting off this front is a worse compromise than another setting of the same
    controller (for the SSHC, a ``Q_p`` so large that the wandering hand meets the box edges
    retains less *and* drifts more), so it says nothing about the controller's frontier.
    """

    def beaten(a: tuple[float, float]) -> bool:
        return any(b[0] >= a[0] and b[1] <= a[1] and b != a for b in points)

    return sorted({a for a in points if not beaten(a)})


def _drift_ratios(curve: list[tuple[float, float]], reference: list[tuple[float, float]]) -> list[float]:
    """``drift(curve) / drift(reference)`` at each point of the reference's Pareto front whose
    retained fraction lies within the curve's front (the curve's front linearly interpolated)."""
    ret, drift = np.array(pareto_front(curve)).T
    return [
        float(np.interp(r, ret, drift) / d) for r, d in pareto_front(reference) if ret.min() <= r <= ret.max()
    ]


def _beats_every_point(curve: list[tuple[float, float]], reference: list[tuple[float, float]]) -> bool:
    """True if ``curve``'s Pareto front beats every point of ``reference``'s: at equal retained
    fraction with less drift where the point's retained fraction lies within ``curve``'s front
    (linearly interpolated), and outright (as much retained or more at less drift, or more retained
    at no more drift) where it lies outside."""
    front = pareto_front(curve)
    ret, drift = np.array(front).T
    for r, d in pareto_front(reference):
        if ret.min() <= r <= ret.max():
            if not float(np.interp(r, ret, drift)) < d:
                return False
        elif not any((rs >= r and ds < d) or (rs > r and ds <= d) for rs, ds in front):
            return False
    return True


def _curve(knob: str, values: tuple[float, ...], points: list[tuple[float, float]]) -> dict[str, object]:
    return {
        knob: list(values),
        "retained_fraction": [p[0] for p in points],
        "drift_rms": [p[1] for p in points],
    }


def run_frontier(config: ReproduceConfig, progress: ProgressFn | None = None) -> dict[str, dict[str, object]]:
    """Scenario 7: ``drift_rms`` against ``retained_fraction`` while sweeping each SSHC's compliance
    knob and the inverse-feedback cutoff. An SSHC's knob is its rest model's threshold
    (:data:`FRONTIER_REST_THRESHOLDS`) when it has one, else its position process noise (fixed and
    adaptive ``Q_p``, :data:`FRONTIER_Q_P_SCALES`, :data:`FRONTIER_ADAPTIVE_Q_P_SCALES`).

    ``comparison`` compares Pareto fronts (:func:`pareto_front`): at every point of inverse
    feedback's front whose retained fraction lies within the SSHC front's range, the SSHC front's
    drift (linearly interpolated) over inverse feedback's, ``drift_sshc / drift_if``; a curve
    dominates when every such ratio is below 1 (the comparison at equal retained fraction).
    ``*_beats_every_point`` is the stricter test that also covers inverse feedback's front points
    outside the SSHC front's range, each beaten outright by one of its points
    (:func:`_beats_every_point`). ``progress(done, total, label)`` is called after each point.
    """
    sweeps = {
        "sshc": _compliance_sweep(config, "sshc", FRONTIER_Q_P_SCALES),
        "sshc_adaptive": _compliance_sweep(config, "sshc_adaptive", FRONTIER_ADAPTIVE_Q_P_SCALES),
    }
    tick = ticker(progress, sum(len(s[1]) for s in sweeps.values()) + len(FRONTIER_CUTOFFS_HZ))

    def point(controller: Controller, label: str) -> tuple[float, float]:
        value = _frontier_point(config, controller)
        tick(label)
        return value

    sshc_pts, adaptive_pts = (
        [point(ctl, f"{name} {knob} {v:g}") for v, ctl in zip(values, ctls, strict=True)]
        for name, (knob, values, ctls) in sweeps.items()
    )
    if_pts = [
        point(make_controllers(config, cutoff_hz=c)["inverse_feedback"], f"inverse {c:g} Hz")
        for c in FRONTIER_CUTOFFS_HZ
    ]
    fixed_ratios = _drift_ratios(sshc_pts, if_pts)
    adaptive_ratios = _drift_ratios(adaptive_pts, if_pts)
    return {
        "sshc": _curve(sweeps["sshc"][0], sweeps["sshc"][1], sshc_pts),
        "sshc_adaptive": _curve(sweeps["sshc_adaptive"][0], sweeps["sshc_adaptive"][1], adaptive_pts),
        "inverse_feedback": _curve("cutoff_hz", FRONTIER_CUTOFFS_HZ, if_pts),
        "comparison": {
            "drift_ratio_at_equal_retained": fixed_ratios,
            "sshc_dominates": bool(fixed_ratios) and all(r < 1.0 for r in fixed_ratios),
            "sshc_beats_every_point": _beats_every_point(sshc_pts, if_pts),
            "adaptive_drift_ratio_at_equal_retained": adaptive_ratios,
            "sshc_adaptive_dominates": bool(adaptive_ratios) and all(r < 1.0 for r in adaptive_ratios),
            "sshc_adaptive_beats_every_point": _beats_every_point(adaptive_pts, if_pts),
        },
    }


def _compliance_sweep(
    config: ReproduceConfig, name: str, scales: tuple[float, ...]
) -> tuple[str, tuple[float, ...], list[Controller]]:
    """The knob, its values and the controllers of SSHC ``name``'s frontier (see :func:`run_frontier`)."""
    base = make_controllers(config)[name]
    if "rest_hold" in getattr(base, "feature_names", ()):
        sshc = cast(SSHController, base)
        rest: list[Controller] = [with_threshold(sshc, h) for h in FRONTIER_REST_THRESHOLDS]
        return "threshold", FRONTIER_REST_THRESHOLDS, rest
    if name == "sshc_adaptive":
        return "q_p_scale", scales, [make_controllers(config, adaptive_q_p_scale=s)[name] for s in scales]
    return "q_p_scale", scales, [make_controllers(config, q_p_scale=s)[name] for s in scales]


def fig5_trajectories(config: ReproduceConfig) -> dict[str, Trajectory]:
    """The first trial of ``fig5`` for each controller, for the figure."""
    plant = paper_hand(noise_sd=config.noise_sd)
    first = _seeds(config, "fig5")[0]
    return {
        name: simulate(ctl, plant, paper.fig5(), np.random.default_rng(first))
        for name, ctl in make_controllers(config).items()
    }
