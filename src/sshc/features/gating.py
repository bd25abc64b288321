"""Innovation gating of the feedback block: per-joint leave-one-out test and the block NIS test.

With ``e`` the feedback innovation and ``S_f = J P_pp J^T + R_f`` its covariance:

* per joint, the leave-one-out residual ``r_i = (S_f^-1 e)_i / sqrt((S_f^-1)_ii)`` is joint i's
  innovation standardised against what the other joints predict for it. The worst joint with
  ``|r_i| > joint_threshold`` is rejected and the test repeated on the rest (or, with
  ``huber=True``, every such joint keeps its row with ``R`` scaled by ``|r_i| / threshold``);
* with ``block=True``, the block's NIS ``e^T S_f^-1 e`` over the remaining joints is compared with
  the chi-square quantile of probability ``1 - nis_false_alarm``; above it the whole block is
  dropped.

``joint_threshold = 4``: under the model ``r_i ~ N(0, 1)``, so a good joint is rejected with
probability 6.3e-5 per sample. Since ``r_i^2 <= NIS`` for every i (Cauchy-Schwarz), a step whose
NIS is below both thresholds gates nothing: the controller runs the test only on the others. A
joint (or the block) rejected ``readmit_after`` samples in a row is read again, and stays read
while it settles (its count drops by one per passed sample), so a real change (a push, a contact)
is never locked out.

For ``after_restart_s`` after a restart has moved a member's estimate (the stall or push restart,
or any feature that moves it before the prediction), that member's gate is open: its innovations
then measure the restart's own error, which the filter is still taking in, not a sensor's. Without
this, a restart that overshoots (a reversal in continuous free motion, where the stall posterior
is broad) has the gate reject the very readings that correct it.

A reading left out alone (the only one of its member, with none left out in the
``outlier_after_s`` before) is an outlier: the mean is updated without it and the covariance as
if it had been read. The mean is exactly that of the update without it; the covariance is
smaller by one sample of one joint (of the hundreds the steady state weighs), and for an affine
map it stays on its data-free path, where the factor memo holds it. Readings left out together
or in a cluster (a contact, a release) are a change, not an outlier: both are conditioned on the
rows read, and the covariance grows as the readings are lost.

The defaults gate what a gate is for, single-sample outliers: ``readmit_after = 1`` reads a
deviation again from its second sample on, and the block gate is off. A longer lock-out, or
dropping the whole block, also drops the evidence of a real contact: on the 20-joint MPL hand a
lock-out of 25 samples delayed the release from 0.16 s to 0.24-0.26 s, and one of 3 samples to
0.22 s after a 4 s hold, while the object held several fingers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from sshc._validate import BoolArray, FloatArray, as_nonnegative_int, as_positive
from sshc.estimation.kernels.base import FeedbackPrecision

__all__ = [
    "GateResult",
    "Gating",
    "chi2_quantile",
    "gate_feedback",
    "leave_one_out",
    "passed_runs",
    "passes_first_test",
    "passes_precision_test",
]


@dataclass(frozen=True)
class Gating:
    """Settings of the innovation gate (see the module docstring).

    Parameters
    ----------
    joint_threshold : float
        Per-joint gate on the leave-one-out standardised residual, in standard deviations.
    nis_false_alarm : float
        False-alarm probability of the block NIS chi-square gate, in (0, 1).
    huber : bool
        Down-weight outlying joints instead of rejecting them.
    readmit_after : int
        Consecutive rejections after which a joint or the block is read again (>= 1).
    block : bool
        Also gate the whole feedback block on its NIS.
    after_restart_s : float
        Seconds after a restart moved a member's estimate during which its gate is open (>= 0).
    outlier_after_s : float
        A single reading left out (by this gate or by the jump test) after this many seconds in
        which the member left none out is an outlier: the mean is updated without it, the
        covariance as if it had been read (>= 0). Readings left out together or in a cluster
        condition both without them.
    """

    joint_threshold: float = 4.0
    nis_false_alarm: float = 1e-4
    huber: bool = False
    readmit_after: int = 1
    block: bool = False
    after_restart_s: float = 1.2
    outlier_after_s: float = 0.5

    def __post_init__(self) -> None:
        as_positive("joint_threshold", self.joint_threshold)
        if isinstance(self.nis_false_alarm, (bool, str)) or not 0.0 < float(self.nis_false_alarm) < 1.0:
            raise ValueError(f"nis_false_alarm: must lie in (0, 1), got {self.nis_false_alarm!r}")
        if not isinstance(self.huber, bool):
            raise ValueError(f"huber: must be True or False, got {self.huber!r}")
        if as_nonnegative_int("readmit_after", self.readmit_after) < 1:
            raise ValueError("readmit_after: must be >= 1")
        if not isinstance(self.block, bool):
            raise ValueError(f"block: must be True or False, got {self.block!r}")
        for name in ("after_restart_s", "outlier_after_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name}: expected a real number, got {value!r}")
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")

    def nis_threshold(self, dof: int) -> float:
        """The chi-square quantile with ``dof`` degrees of freedom for :attr:`nis_false_alarm`."""
        return chi2_quantile(1.0 - self.nis_false_alarm, dof)


@lru_cache(maxsize=256)
def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile of ``probability`` with ``dof`` degrees of freedom."""
    # scipy.stats.chi2.ppf's own formula: scipy.stats would take a second to import mid-session.
    return float(chdtri(dof, 1.0 - probability))


def passed_runs(run: NDArray[np.int64], valid: BoolArray, readmit_after: int) -> NDArray[np.int64]:
    """The failure counts after a step in which every joint of ``valid`` passed (any shape)."""
    readmit = run >= readmit_after
    out = run.copy()
    settling = valid & readmit
    out[settling] -= 1
    out[valid & ~(readmit & (out >= readmit_after))] = 0
    return out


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


def leave_one_out(s_sub: FloatArray, e_sub: FloatArray) -> tuple[FloatArray, float] | None:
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
    settings: Gating,
    innovation: FloatArray,
    s_f: FloatArray,
    valid: BoolArray,
    joint_run: IntArray,
    block_run: int,
) -> GateResult:
    """Per-joint leave-one-out gate, then the block NIS gate, on the feedback innovation.

    Parameters
    ----------
    settings : Gating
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
    while keep.any():
        idx = np.flatnonzero(keep)
        stats = leave_one_out(s_f[np.ix_(idx, idx)], innovation[idx])
        if stats is None:
            break
        over = np.abs(stats[0]) > thr
        failed[idx[over]] = True
        if settings.huber:
            r_scale[idx[over]] = np.abs(stats[0][over]) / thr
            break
        removable = over & ~readmit[idx]
        if not removable.any():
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
    over_block = settings.block and nis > threshold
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


#: The leave-one-out factors of recent covariances S_f (an affine map's settle and repeat), by bytes.
_INFO: dict[bytes, tuple[FloatArray, FloatArray, bool] | None] = {}


def passes_precision_test(gating: Gating, innovation: FloatArray, precision: FeedbackPrecision) -> bool:
    """:func:`passes_first_test` with every row used, from ``S_f^-1`` as the update had it
    (:class:`~sshc.estimation.kernels.base.FeedbackPrecision`): the leave-one-out residual of joint
    i is ``(S_f^-1 e)_i / sqrt((S_f^-1)_ii)``.

    Compared squared, with a margin of :data:`PRECISION_SLACK` for the rounding: True only where
    the first test passes for certain; a False sends the step to the gate's own test, which decides
    on the first test's numbers."""
    solved, diagonal = precision.solve_and_diagonal(innovation)
    # A finite sum means every entry is finite (a huge one that overflows it answers False: safe).
    if not (math.isfinite(float(solved.sum())) and float(diagonal.min()) > 0.0):
        return False
    limit = gating.joint_threshold**2 * (1.0 - PRECISION_SLACK)
    return bool(np.all(solved * solved <= limit * diagonal))


#: Relative margin of :func:`passes_precision_test` below the gate's threshold.
PRECISION_SLACK = 1e-9


def passes_first_test(
    gating: Gating, innovation: FloatArray, s_f: FloatArray, used: BoolArray | None = None
) -> bool:
    """True when every used joint's leave-one-out residual is within the gate: the first test of
    :func:`gate_feedback`, on the same numbers, so that the gate would leave everything in
    (``used`` None: every joint). A False may also mean that it could not tell cheaply; the gate
    then decides on its own test."""
    if used is not None:
        idx = np.flatnonzero(used)
        if idx.size == 0:
            return False
        if idx.size < used.size:
            stats = leave_one_out(s_f[np.ix_(idx, idx)], innovation[idx])
            return stats is not None and not bool(np.any(np.abs(stats[0]) > gating.joint_threshold))
    # Every row: the same inverse, diagonal and test as leave_one_out, the inverse remembered.
    key = s_f.tobytes()
    if key not in _INFO:
        try:
            info = np.linalg.inv(s_f)
        except np.linalg.LinAlgError:
            info = None
        if len(_INFO) > 64:
            _INFO.clear()
        if info is None or not bool(np.all(np.diag(info) > 0.0)):
            _INFO[key] = None
        else:
            _INFO[key] = (info, np.sqrt(np.diag(info)), True)
    entry = _INFO[key]
    if entry is None or not entry[2]:
        return False
    a = entry[0] @ innovation
    if not math.isfinite(float(a.sum())):  # a finite sum: every entry finite (an overflow: False)
        return False
    # No entry above the threshold: its largest is not (finite entries; one call fewer than any()).
    return float(np.abs(a / entry[1]).max()) <= gating.joint_threshold
