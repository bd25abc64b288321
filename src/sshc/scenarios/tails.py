"""Per-trial distributions of the release and along claims: mean, p95 and worst, not only means.

:func:`tail_stats` summarises one metric's per-trial values. Quantiles are empirical order
statistics (no interpolation): ``p95`` of a latency is the smallest value that at least 95 % of
trials are at or below, and a trial whose event never happened (NaN: the finger never left the
object) counts as later than every other, so ``p95`` and ``worst`` are NaN (``null``, "never")
as soon as enough trials never released. For a fraction to keep (``worse="low"``) the tail is the
low one: ``p05``, and ``worst`` is the smallest.

:func:`run_tails` runs the reproduction's release (every hold time) and along trials with the
reproduction's controllers (and its SSHC with the rest model) and seeds, and returns per-trial
values and their tails.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from sshc._progress import ProgressFn, ticker
from sshc.controllers.base import Controller
from sshc.controllers.sshc import SSHController
from sshc.controllers.variants import with_push_restart
from sshc.plants.kinematic import paper_hand
from sshc.scenarios import paper
from sshc.scenarios.reproduce import SCENARIO_IDS, ReproduceConfig, make_controllers
from sshc.scenarios.trials import run_paired_push_trials, run_trials, trial_seeds

__all__ = ["along_tails", "empirical_quantile", "release_tails", "run_tails", "tail_stats"]


def empirical_quantile(values: ArrayLike, q: float, *, missing_high: bool = True) -> float:
    """The ``ceil(q n)``-th smallest of ``values`` (n,), NaN counted as larger than everything
    (``missing_high``) or smaller; NaN if that order statistic is a missing value."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("values: need at least one trial")
    if not 0.0 < q <= 1.0:
        raise ValueError(f"q: must lie in (0, 1], got {q!r}")
    fill = math.inf if missing_high else -math.inf
    ordered = np.sort(np.where(np.isnan(v), fill, v))
    value = float(ordered[max(math.ceil(q * v.size), 1) - 1])
    return value if math.isfinite(value) else float("nan")


def tail_stats(values: ArrayLike, worse: Literal["high", "low"] = "high") -> dict[str, float]:
    """``trials``, ``never`` (missing events), ``mean`` and ``sd`` (over trials with the event),
    ``p50``, the bad tail (``p95`` for ``worse="high"``, ``p05`` for ``"low"``) and ``worst``."""
    if worse not in ("high", "low"):
        raise ValueError(f"worse: must be 'high' or 'low', got {worse!r}")
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("values: need at least one trial")
    finite = v[np.isfinite(v)]
    high = worse == "high"
    out = {
        "trials": float(v.size),
        "never": float(np.isnan(v).sum()),
        "mean": float(finite.mean()) if finite.size else float("nan"),
        "sd": float(finite.std(ddof=1)) if finite.size > 1 else 0.0,
        "p50": empirical_quantile(v, 0.5, missing_high=high),
    }
    if high:
        out["p95"] = empirical_quantile(v, 0.95)
        out["worst"] = empirical_quantile(v, 1.0)
    else:
        out["p05"] = -empirical_quantile(-v, 0.95)
        out["worst"] = -empirical_quantile(-v, 1.0)
    return out


def _seeds(config: ReproduceConfig, scenario: str, variant: int = 0) -> list[list[int]]:
    return trial_seeds(config.seed, SCENARIO_IDS[scenario], config.trials, variant)


def _values(rows: Sequence[dict[str, float]], key: str) -> list[float | None]:
    return [None if not math.isfinite(r[key]) else float(r[key]) for r in rows]


def release_tails(config: ReproduceConfig, controller: Controller) -> dict[str, Any]:
    """Per hold time T: the per-trial release latencies (None: never released) and their tails,
    on the reproduction's seeds (the same trials as its ``release`` means)."""
    plant = paper_hand(noise_sd=config.noise_sd)
    out: dict[str, Any] = {}
    for i, hold in enumerate(paper.RELEASE_HOLD_TIMES):
        metric = partial(lambda traj, h: {"latency_s": paper.release_latency(traj, h)}, h=hold)
        rows = run_trials(controller, plant, paper.release(hold), metric, _seeds(config, "release", i))
        values = _values(rows, "latency_s")
        raw = [math.nan if x is None else x for x in values]
        out[f"T{hold:g}"] = {"latency_s": values, **tail_stats(raw, "high")}
    return out


def along_tails(config: ReproduceConfig, controller: Controller) -> dict[str, Any]:
    """The per-trial retained fractions of the ``along`` push (paired) and their tails."""
    plant = paper_hand(noise_sd=config.noise_sd)
    rows = run_paired_push_trials(
        controller, plant, paper.along(), paper.push_direction_along(), _seeds(config, "along")
    )
    values = [r["fraction"] for r in rows]
    return {"retained_fraction": values, **tail_stats(values, "low")}


def run_tails(
    config: ReproduceConfig, names: Sequence[str] = ("sshc",), progress: ProgressFn | None = None
) -> dict[str, dict[str, Any]]:
    """``{"release": {CONTROLLER: {"T{T}": ...}}, "along": {CONTROLLER: ...}}`` for the
    reproduction's controllers ``names`` (``config.trials`` trials each); ``"sshc_push"`` is its
    SSHC with the displacement test at rest in the rest model's place
    (:func:`~sshc.controllers.variants.with_push_restart`)."""
    controllers = make_controllers(config)
    sshc = controllers.get("sshc")
    if isinstance(sshc, SSHController):
        controllers["sshc_push"] = with_push_restart(sshc)
    unknown = [n for n in names if n not in controllers]
    if unknown:
        raise ValueError(f"names: unknown controllers {unknown}; expected some of {list(controllers)}")
    tick = ticker(progress, 2 * len(names))
    out: dict[str, dict[str, Any]] = {"release": {}, "along": {}}
    for name in names:
        out["release"][name] = release_tails(config, controllers[name])
        tick(f"{name} release")
        out["along"][name] = along_tails(config, controllers[name])
        tick(f"{name} along")
    return out
