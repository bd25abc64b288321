"""The Bayes push detector that knows a push's size and that it moves one joint, not which joint.

The direction-known detector of :mod:`sshc.scenarios.push_bound` is told the push's size and
direction. The rest model (:mod:`sshc.features.rest_cusum`) is built to assume less: a push of
given size of ONE joint, either sign, at an unknown time. This module is the optimum for that
information: a bank of CUSUMs in the whitened manifold coordinates.

Geometry. With a map of Jacobian ``J`` (N, M) at the posture (an affine map's ``W``) and feedback
noise ``R = sigma^2 I``, the weighted least-squares position of a feedback sample has covariance
``sigma^2 (J^T J)^-1``. With ``J^T J = L L^T`` (Cholesky), the whitened position
``u = L^T p / sigma`` has standard normal noise in M dimensions, and a push of ``size`` along the
unit joint-space direction ``d`` moves it by ``v = L^-1 J^T d size / sigma`` (:func:`whitened_push`),
whose length is the per-sample snr of :func:`~sshc.scenarios.push_bound.push_snr`. A whitened
displacement ``x`` is the joint-space displacement ``J L^-T x sigma``, of the same length times
``sigma``.

The bank (:func:`bank_templates`) holds ``+v_n`` and ``-v_n`` for each joint ``n`` the manifold
moves. :func:`bayes_bank_observer` runs Page's CUSUM of each template's log-likelihood ratio
``v . (y - r) - |v|^2 / 2`` against the held reference ``r``; when the highest above the threshold
fires, the reference is held at the mean of the feedback since that CUSUM's onset (its last zero),
projected onto the firing template's line through the reference it replaces (the maximum-likelihood
position if that template is the push), and later samples keep refining that mean. Its retained
fraction is the held displacement's component along the true push, ``x . v / |v|^2``: for a push
of one joint inside the manifold (``|v| = size / sigma``, as the ``along`` push) that is the pushed
joint's retained displacement over the push's size, the controllers' metric (``tests/test_push_bank.py``
checks that algebra). With one template pair ``+-v`` in one dimension it is the direction-known
detector, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular

from sshc._validate import FloatArray, as_positive, as_vector
from sshc.scenarios.push_bound import ObserverRuns
from sshc.synergy.base import SynergyMap

__all__ = ["bank_templates", "bayes_bank_observer", "whitened_push"]


def _whitener(synergy: SynergyMap, at: ArrayLike | None) -> tuple[FloatArray, FloatArray]:
    """The map's Jacobian (N, M) at ``at`` and the Cholesky factor ``L`` of ``J^T J`` (M, M)."""
    box = synergy.control_box
    p = (box.lower + box.upper) / 2.0 if at is None else as_vector("at", at, synergy.n_controls)
    affine = synergy.affine()
    jac = np.asarray(affine[1] if affine is not None else synergy.jacobian(p), dtype=np.float64)
    try:
        chol = np.linalg.cholesky(jac.T @ jac)
    except np.linalg.LinAlgError as exc:
        raise ValueError("synergy: J^T J is singular at the posture (the feedback does not fix p)") from exc
    return jac, chol


def whitened_push(
    synergy: SynergyMap, direction: ArrayLike, size: float, noise_sd: float, at: ArrayLike | None = None
) -> FloatArray:
    """Where a push of ``size`` along unit joint ``direction`` (N,) moves the whitened position (M,),
    seen at ``at`` (M,; default the control box's centre) under feedback noise ``noise_sd``."""
    d = as_vector("direction", direction, synergy.n_joints)
    norm = float(np.linalg.norm(d))
    if norm == 0.0:
        raise ValueError("direction: must be nonzero")
    as_positive("size", size)
    as_positive("noise_sd", noise_sd)
    jac, chol = _whitener(synergy, at)
    v = solve_triangular(chol, jac.T @ (d / norm), lower=True)
    return np.asarray(v * (float(size) / float(noise_sd)))


def bank_templates(
    synergy: SynergyMap, size: float, noise_sd: float, at: ArrayLike | None = None
) -> FloatArray:
    """The bank of a push of ``size`` of one joint, either sign: ``+v_n`` for every joint the
    manifold moves, then ``-v_n`` in the same order, shape (2K, M) (:func:`whitened_push`; for the
    paper's hand K = 3, the six one-joint directions)."""
    as_positive("size", size)
    as_positive("noise_sd", noise_sd)
    jac, chol = _whitener(synergy, at)
    v = solve_triangular(chol, jac.T, lower=True).T * (float(size) / float(noise_sd))  # (N, M)
    length = np.linalg.norm(v, axis=1)
    v = v[length > 1e-12 * length.max()]
    return np.concatenate([v, -v])


def _checked_bank(templates: ArrayLike, truth: ArrayLike) -> tuple[FloatArray, FloatArray]:
    v = np.array(templates, dtype=np.float64)
    if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 1:
        raise ValueError(f"templates: expected a (K, M) array with K, M >= 1, got shape {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(np.einsum("km,km->k", v, v) == 0.0):
        raise ValueError("templates: every row must be finite and nonzero")
    vt = as_vector("truth", truth, v.shape[1])
    if not np.any(vt != 0.0):
        raise ValueError("truth: must be nonzero")
    return v, vt


def bayes_bank_observer(
    templates: ArrayLike,
    truth: ArrayLike,
    thresholds: ArrayLike,
    *,
    trials: int,
    n_steps: int,
    push: tuple[int, int] | None,
    seed: int | np.random.Generator,
    retain_window: tuple[int, int] | None = None,
) -> ObserverRuns:
    """Run the bank's detector-then-estimator for each threshold (H,) over ``trials`` runs of
    ``n_steps`` samples in whitened coordinates (M,).

    Parameters
    ----------
    templates : array_like, shape (K, M)
        The pushes the bank tests (:func:`bank_templates`), each nonzero.
    truth : array_like, shape (M,)
        The push that happens: it holds the hand displaced by ``truth`` from where it found it over
        samples ``push = (start, stop)`` (None: no push); its length is the per-sample snr.
    thresholds : array_like, shape (H,)
        CUSUM thresholds (nats), each finite and > 0; all see the same noise.
    retain_window : (int, int), optional
        Samples where ``retained`` is read (default the last 10).

    Returns
    -------
    ObserverRuns
        Arrays (H, B): ``retained`` is the held displacement's component along ``truth`` over its
        length (``x . v / |v|^2``), ``drift_rms`` the RMS length of the held displacement over the
        run over ``|truth|``.
    """
    v, vt = _checked_bank(templates, truth)
    h = np.asarray(thresholds, dtype=np.float64).reshape(-1, 1, 1)
    if h.size == 0 or np.any(~np.isfinite(h)) or np.any(h <= 0.0):
        raise ValueError("thresholds: must be finite numbers > 0")
    if trials < 1 or n_steps < 1:
        raise ValueError(f"trials, n_steps: must be >= 1, got {trials!r}, {n_steps!r}")
    if push is not None and not 0 <= push[0] < push[1] <= n_steps:
        raise ValueError(f"push: expected 0 <= start < stop <= {n_steps}, got {push!r}")
    lo, hi = retain_window if retain_window is not None else (max(n_steps - 10, 0), n_steps)
    if not 0 <= lo < hi <= n_steps:
        raise ValueError(f"retain_window: expected 0 <= start < stop <= {n_steps}, got {retain_window!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    # A template twice is one CUSUM twice (on the paper's hand, the index pushed open is the thumb
    # pushed closed): keep each once, in the order given.
    v = v[np.sort(np.unique(v, axis=0, return_index=True)[1])]
    k_templates, m = v.shape
    shape = (h.shape[0], trials)
    half = 0.5 * np.einsum("km,km->k", v, v)  # (K,)
    # Unit templates: sqrt(v . v) is |v| exactly in one dimension, so there the unit is +-1.
    unit = v / np.sqrt(np.einsum("km,km->k", v, v))[:, None]
    truth_length = float(np.sqrt(vt @ vt))
    truth_unit = vt / truth_length
    r = np.zeros((*shape, m))  # the held reference: the commanded displacement
    s = np.zeros((*shape, k_templates))
    onset_sum, onset_n = np.zeros((*shape, k_templates, m)), np.zeros((*shape, k_templates))
    seg_sum, seg_n = np.zeros((*shape, m)), np.zeros(shape)  # feedback since the last restart
    anchor, line = np.zeros((*shape, m)), np.zeros((*shape, m))  # the firing template's line
    held = np.zeros(shape, dtype=bool)  # False: the reference is the known start, exactly
    detected = np.zeros(shape, dtype=bool)
    false_alarms = np.zeros(shape, dtype=np.int64)
    square_sum, retain_sum = np.zeros(shape), np.zeros((*shape, m))
    base = np.zeros((*shape, m))  # where the push found the hand
    for k in range(n_steps):
        noise = rng.standard_normal((trials, m))  # row by row: the stream of one (n_steps, B, M) draw
        pushed = push is not None and push[0] <= k < push[1]
        if push is not None and k == push[0]:
            base = r.copy()
        y = (base + vt if pushed else r) + noise
        s = s + (y - r) @ v.T - half
        quiet = s <= 0.0
        s = np.where(quiet, 0.0, s)
        onset_sum = np.where(quiet[..., None], 0.0, onset_sum + y[:, :, None, :])
        onset_n = np.where(quiet, 0.0, onset_n + 1.0)
        seg_sum, seg_n = seg_sum + y, seg_n + 1.0
        fired = s > h
        alarm = np.asarray(fired.any(axis=-1))
        if alarm.any():
            if pushed:
                detected |= alarm
            else:
                false_alarms += alarm
            # The restart follows the CUSUM that stands highest above the threshold.
            which = np.argmax(np.where(fired, s, -np.inf), axis=-1)
            seg_sum = np.where(
                alarm[..., None], np.take_along_axis(onset_sum, which[..., None, None], 2)[:, :, 0], seg_sum
            )
            seg_n = np.where(alarm, np.take_along_axis(onset_n, which[..., None], 2)[..., 0], seg_n)
            anchor = np.where(alarm[..., None], r, anchor)
            line = np.where(alarm[..., None], unit[which], line)
            held |= alarm
            s = np.where(alarm[..., None], 0.0, s)
            onset_sum = np.where(alarm[..., None, None], 0.0, onset_sum)
            onset_n = np.where(alarm[..., None], 0.0, onset_n)
        mean = seg_sum / np.maximum(seg_n, 1.0)[..., None]
        # The mean projected onto the line through the anchor: the mean less its off-line part
        # (written so that in one dimension, where that part is exactly zero, it is the mean itself).
        dev = mean - anchor
        off_line = dev - line * np.einsum("hbm,hbm->hb", dev, line)[..., None]
        r = np.where(held[..., None], mean - off_line, 0.0)
        square_sum += np.einsum("hbm,hbm->hb", r, r)
        if lo <= k < hi:
            retain_sum += r
    return ObserverRuns(
        detected=detected,
        false_alarms=false_alarms,
        retained=((retain_sum / (hi - lo) - base) @ truth_unit) / truth_length,
        drift_rms=np.sqrt(square_sum / n_steps) / truth_length,
    )
