"""Runtime cost of the safeguards: one step of the fault-tolerant SSHC against the plain one.

Prints figures only; nothing here is asserted in the tests. Usage::

    from sshc.safe_bench import format_safeguard_cost, safeguard_cost
    print(format_safeguard_cost(safeguard_cost()))
"""

from __future__ import annotations

import time

import numpy as np

from sshc.controllers.safe import SafeSSHController
from sshc.controllers.sshc import SSHController
from sshc.estimation.defaults import default_params
from sshc.estimation.ekf import initial_state, sshc_step
from sshc.estimation.robust import RobustSettings, robust_initial_state, robust_step
from sshc.synergy.linear import paper_synergy

__all__ = ["format_safeguard_cost", "safeguard_cost"]


def _per_step(fn: object, steps: int, repeats: int) -> float:
    """Best of ``repeats`` runs of ``fn(k)`` over ``steps`` steps, microseconds per step."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for k in range(steps):
            fn(k)  # type: ignore[operator]
        best = min(best, (time.perf_counter() - start) / steps)
    return float(best * 1e6)


def safeguard_cost(steps: int = 2000, repeats: int = 3, seed: int = 0) -> dict[str, float]:
    """Microseconds per step on the paper's hand at the default SSHC, clean inputs.

    ``plain_step`` :func:`~sshc.estimation.ekf.sshc_step`; ``robust_step`` the pure robust step
    (gating, masks, guarded factorisation); ``plain_controller`` / ``safe_controller`` the
    stateful shells (input checks, watchdog, guarded output); ``*_dropout`` the same with 30% of
    the feedback missing (the masked update path).
    """
    params = default_params(paper_synergy())
    rng = np.random.default_rng(seed)
    g = params.synergy
    feedback = g(np.array([0.5, -0.3])) + rng.normal(0.0, 0.5, (steps, 3))
    commands = rng.normal(0.0, 0.3, (steps, 2))
    dropped = np.where(rng.random((steps, 3)) < 0.3, np.nan, feedback)
    settings = RobustSettings()
    holder: dict[str, object] = {}

    def plain(k: int) -> None:
        holder["s"], _ = sshc_step(params, holder["s"], feedback[k], commands[k])  # type: ignore[arg-type]

    def robust(k: int, fb: np.ndarray = feedback) -> None:
        state = holder["r"]
        window = np.concatenate([state.filter.commands[1:], commands[k][None]])  # type: ignore[attr-defined]
        holder["r"], _ = robust_step(params, settings, state, fb[k], window)  # type: ignore[arg-type]

    def reset() -> None:
        base = initial_state(params, np.array([0.5, -0.3]))
        holder["s"], holder["r"] = base, robust_initial_state(params, base)

    reset()
    out = {"plain_step": _per_step(plain, steps, repeats)}
    reset()
    out["robust_step"] = _per_step(robust, steps, repeats)
    reset()
    out["robust_step_dropout"] = _per_step(lambda k: robust(k, dropped), steps, repeats)
    plain_ctl, safe_ctl = SSHController(params), SafeSSHController(params)
    out["plain_controller"] = _per_step(lambda k: plain_ctl.step(feedback[k], commands[k]), steps, repeats)
    out["safe_controller"] = _per_step(lambda k: safe_ctl.step(feedback[k], commands[k]), steps, repeats)
    out["safe_controller_dropout"] = _per_step(
        lambda k: safe_ctl.step(dropped[k], commands[k]), steps, repeats
    )
    out["safeguard_overhead_us"] = out["safe_controller"] - out["plain_controller"]
    out["safeguard_ratio"] = out["safe_controller"] / out["plain_controller"]
    return out


def format_safeguard_cost(figures: dict[str, float]) -> str:
    """One line per figure of :func:`safeguard_cost`."""
    lines = []
    for key, value in figures.items():
        unit = "x" if key.endswith("ratio") else "us/step"
        lines.append(f"{key:26s} {value:9.1f} {unit}")
    return "\n".join(lines)
