"""Innovation gating of the feedback block: per-joint leave-one-out test and the block NIS test.

Part of the robust SSHC; the thresholds and their rationale are documented in
:mod:`sshc.estimation.robust`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sshc._validate import BoolArray, FloatArray

if TYPE_CHECKING:
    from sshc.estimation.robust import RobustSettings

__all__ = ["GateResult", "gate_feedback"]

IntArray = NDArray[np.int64]


class GateResult(NamedTuple):
    """Outcome of :func:`gate_feedback`; arrays are ``(N,)``."""

    accepted: BoolArray
    r_scale: FloatArray
    nis: float
    nis_dof: int
    nis_threshold: float
    block_gated: bool
    gated: tuple[int, ...]
    weighted: tuple[int, ...]
    readmitted: tuple[int, ...]
    joint_run: IntArray
    block_run: int


def _loo(s_sub: FloatArray, e_sub: FloatArray) -> tuple[FloatArray, float] | None:
    """Leave-one-out standardised residuals and NIS of a block, or None if ``S`` is unusable."""
    try:
        info = np.linalg.inv(s_sub)
    except np.linalg.LinAlgError:
        return None
    a = info @ e_sub
    diag = np.diag(info)
    if not (np.all(np.isfinite(a)) and np.all(diag > 0.0)):
        return None
    return a / np.sqrt(diag), float(e_sub @ a)


def gate_feedback(
    settings: RobustSettings,
    innovation: FloatArray,
    s_f: FloatArray,
    valid: BoolArray,
    joint_run: IntArray,
    block_run: int,
) -> GateResult:
    """Per-joint leave-one-out gate, then the block NIS gate, on the feedback innovation.

    Parameters
    ----------
    settings : RobustSettings
    innovation : ndarray, shape (N,)
        Feedback innovation ``p'_f - G(p)``; only ``valid`` entries are read.
    s_f : ndarray, shape (N, N)
        Its covariance ``J P_pp J^T + R_f``.
    valid : ndarray of bool, shape (N,)
    joint_run, block_run : ndarray of int64 (N,), int
        Consecutive failures so far (see :class:`RobustState`).
    """
    thr = settings.joint_threshold
    n = innovation.shape[0]
    run = joint_run.copy()
    readmit = run >= settings.readmit_after
    keep = valid.copy()
    r_scale = np.ones(n)
    gated: list[int] = []
    failed = np.zeros(n, dtype=bool)
    stats = None
    while np.any(keep):
        idx = np.flatnonzero(keep)
        stats = _loo(s_f[np.ix_(idx, idx)], innovation[idx])
        if stats is None:
            break
        over = np.abs(stats[0]) > thr
        failed[idx[over]] = True
        if settings.huber:
            r_scale[idx[over]] = np.abs(stats[0][over]) / thr
            break
        removable = over & ~readmit[idx]
        if not np.any(removable):
            break
        worst = idx[np.flatnonzero(removable)[np.argmax(np.abs(stats[0][removable]))]]
        keep[worst] = False
        gated.append(int(worst))
    # A joint read again after a persistent failure stays read while it settles: each pass takes
    # one off its count (capped at twice ``readmit_after``), and it is gated again only once the
    # count has dropped below ``readmit_after``. Without this hysteresis one noisy pass would make a
    # real change (a contact) gateable again at once, and it would be locked out in bursts.
    cap = 2 * settings.readmit_after
    passed = valid & ~failed
    settling = passed & readmit
    run[failed] = np.minimum(run[failed] + 1, cap)
    run[settling] -= 1
    run[passed & ~(readmit & (run >= settings.readmit_after))] = 0
    dof = int(keep.sum())
    if stats is None or dof == 0:
        nan = float("nan")
        return GateResult(keep, r_scale, nan, dof, nan, False, tuple(sorted(gated)), (), (), run, block_run)
    nis = stats[1]
    if settings.huber and np.any(r_scale > 1.0):
        # Huber: the test sees each down-weighted innovation clipped to the threshold's scale.
        idx = np.flatnonzero(keep)
        e_w = innovation[idx] / r_scale[idx]
        nis = float(e_w @ np.linalg.solve(s_f[np.ix_(idx, idx)], e_w))
    threshold = settings.nis_threshold(dof)
    over_block = nis > threshold
    readmitted = tuple(int(i) for i in np.flatnonzero(keep & failed & readmit)) if not settings.huber else ()
    # A joint read again after a persistent failure also opens the block gate: that change is established.
    block_gated = bool(over_block and block_run < settings.readmit_after and not readmitted)
    new_block_run = block_run + 1 if over_block else 0
    weighted = tuple(int(i) for i in np.flatnonzero(r_scale > 1.0))
    if block_gated:
        keep = np.zeros(n, dtype=bool)
    return GateResult(
        keep,
        r_scale,
        nis,
        dof,
        threshold,
        block_gated,
        tuple(sorted(gated)),
        weighted,
        readmitted,
        run,
        new_block_run,
    )
