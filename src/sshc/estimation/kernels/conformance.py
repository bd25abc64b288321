"""One conformance check for every kernel, as :func:`~sshc.plants.contract.check_plant` is for plants.

:func:`check_kernel` runs a kernel and the reference (:class:`ReferenceKernel`) on identical inputs
over every combination of

* map kind: ``affine`` (a :class:`~sshc.synergy.linear.LinearSynergy`), ``nonlinear`` (an analytic
  Jacobian), ``differenced`` (no analytic Jacobian: the map's forward differences);
* feature of the update: ``plain``, ``missing_feedback`` (rows dropped per member),
  ``missing_commands`` (NaN command entries), ``noise_scaling`` (factors on ``Q_p`` and ``R_f``),
  and ``all`` of them together;
* layout: ``single`` (a batch of one: a single controller), ``member`` (one covariance per
  member) and ``shared`` (members of an affine map sharing one covariance, split where their
  masks differ);

and compares every member's mean, covariance and feedback NIS after a few steps, and, where a
kernel returns the feedback block's precision ``S_f^-1``, that it inverts ``S_f = J P_pp J^T + R_f``.
Combinations a kernel does not support (:attr:`~sshc.estimation.kernels.base.Kernel.supports`)
are reported as such, never silently skipped.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sshc._validate import FloatArray
from sshc.estimation.defaults import default_params
from sshc.estimation.filter import Predicted, condition_step, finish_step, predict_step
from sshc.estimation.kernels.base import FeedbackPrecision, Kernel
from sshc.estimation.kernels.reference import ReferenceKernel
from sshc.estimation.layout import FilterState, initial_filter_state, member_covariance
from sshc.estimation.plan import FilterPlan, filter_plan
from sshc.synergy.base import Box, SynergyMap
from sshc.synergy.linear import LinearSynergy

__all__ = ["LAYOUTS", "MAP_KINDS", "UPDATE_FEATURES", "Conformance", "check_kernel"]

MAP_KINDS = ("affine", "nonlinear", "differenced")
UPDATE_FEATURES = ("plain", "missing_feedback", "missing_commands", "noise_scaling", "all")
LAYOUTS = ("single", "member", "shared")


class Conformance(NamedTuple):
    """One cell of the matrix: ``status`` is ``"ok"``, ``"unsupported"`` or ``"not applicable"``."""

    map_kind: str
    feature: str
    layout: str
    status: str
    max_error: float


class _Tanh(SynergyMap):
    """``q = q0 + W tanh(p)``: smooth and nonlinear, analytic Jacobian unless ``analytic=False``."""

    def __init__(self, weights: FloatArray, analytic: bool) -> None:
        self._w, self._analytic = weights, analytic
        self.joint_names = tuple(f"q{i}" for i in range(weights.shape[0]))

    @property
    def n_controls(self) -> int:
        return int(self._w.shape[1])

    @property
    def n_joints(self) -> int:
        return int(self._w.shape[0])

    @property
    def control_box(self) -> Box:
        return Box.uniform(self.n_controls, -2.0, 2.0)

    @property
    def joint_limits(self) -> Box:
        return Box.uniform(self.n_joints, -10.0, 10.0)

    def __call__(self, p: FloatArray) -> FloatArray:
        return np.asarray(self._w @ np.tanh(p), dtype=np.float64)

    def jacobian(self, p: FloatArray) -> FloatArray:
        if not self._analytic:
            return super().jacobian(p)
        return np.asarray(self._w * (1.0 - np.tanh(p) ** 2), dtype=np.float64)


def _map(kind: str, rng: np.random.Generator) -> SynergyMap:
    weights = rng.normal(size=(5, 2))
    if kind == "affine":
        return LinearSynergy(
            rng.normal(size=5), weights, Box.uniform(2, -2.0, 2.0), Box.uniform(5, -10.0, 10.0)
        )
    return _Tanh(weights, analytic=kind == "nonlinear")


def _needs(feature: str, kind: str, layout: str) -> set[str]:
    needs = set()
    if kind != "affine":
        needs.add("nonlinear_map")
    if layout == "shared":
        needs.add("shared_layout")
    if feature in ("missing_feedback", "all"):
        needs.add("missing_feedback")
    if feature in ("missing_commands", "all"):
        needs.add("missing_commands")
    if feature in ("noise_scaling", "all"):
        needs.add("noise_scaling")
    return needs


def _run(
    kernel: Kernel, g: SynergyMap, feature: str, layout: str, seed: int, steps: int
) -> tuple[FilterState, list[FloatArray]]:
    rng = np.random.default_rng(seed)
    params = default_params(g, feedback_variance=0.05, q_p_scale=1e-2)
    plan = filter_plan(params)
    b = 1 if layout == "single" else 4
    start = np.tile(g.control_box.clip(np.full(g.n_controls, 0.1)), (b, 1))
    state = initial_filter_state(plan, start, share=layout == "shared")
    nis = []
    for _ in range(steps):
        command = rng.normal(0.0, 0.3, (b, g.n_controls))
        truth = state.x[:, : g.n_controls] + rng.normal(0.0, 0.05, (b, g.n_controls))
        feedback = np.asarray(g.evaluate_batch(truth)) + rng.normal(0.0, 0.2, (b, g.n_joints))
        valid = None
        q_scale = r_scale = None
        if feature in ("missing_feedback", "all"):
            valid = rng.random((b, g.n_joints)) > 0.3
            if b > 1:
                valid[0] = True  # one member reads every joint
        if feature in ("missing_commands", "all"):
            command[rng.random((b, g.n_controls)) < 0.3] = np.nan
        if feature in ("noise_scaling", "all"):
            q_scale = np.where(rng.random(b) < 0.5, 0.0, rng.uniform(1.0, 50.0, b))
            r_scale = rng.uniform(0.5, 3.0, (b, g.n_joints))
        predicted = predict_step(kernel, plan, state, command, q_scale)
        predicted, posterior = condition_step(kernel, plan, predicted, feedback, valid, r_scale)
        if posterior.feedback_precision is not None:
            _check_precision(plan, predicted, posterior.feedback_precision)
        state = finish_step(plan, predicted, posterior)
        nis.append(posterior.feedback_nis)
    return state, nis


def _check_precision(plan: FilterPlan, predicted: Predicted, precision: FeedbackPrecision) -> None:
    """``S_f^-1`` as the kernel gave it times ``S_f`` is the identity, for the one member of a
    single-group prediction."""
    m = plan.n_controls
    if predicted.linearisation is None:
        assert plan.affine is not None
        jac = plan.affine[1]
    else:
        jac = predicted.linearisation.jacobian[0]
    p_pp = predicted.prior.P[0][:m, :m]
    s_f = jac @ p_pp @ jac.T + plan.r_f[int(predicted.state.group_param[0])]
    eye = np.eye(s_f.shape[0])
    inverse = np.column_stack([precision.solve_and_diagonal(column)[0] for column in eye])
    diagonal = precision.solve_and_diagonal(eye[0])[1]
    error = float(np.max(np.abs(inverse @ s_f - eye)))
    error = max(error, float(np.max(np.abs(diagonal - np.diag(inverse)) / np.diag(inverse))))
    assert error <= 1e-9, f"the kernel's feedback precision is not S_f^-1 (error {error:.3g})"


def check_kernel(kernel: Kernel, *, steps: int = 12, tolerance: float = 1e-9) -> list[Conformance]:
    """Check ``kernel`` against the reference over the whole matrix; return its cells.

    Raises
    ------
    AssertionError
        If a supported combination differs from the reference by more than ``tolerance``
        (relative to the size of the compared numbers, at least 1).
    """
    reference = ReferenceKernel()
    cells = []
    for kind in MAP_KINDS:
        for feature in UPDATE_FEATURES:
            for layout in LAYOUTS:
                if layout == "shared" and kind != "affine":
                    cells.append(Conformance(kind, feature, layout, "not applicable", float("nan")))
                    continue
                if not _needs(feature, kind, layout) <= kernel.supports:
                    cells.append(Conformance(kind, feature, layout, "unsupported", float("nan")))
                    continue
                seed = 1000 + len(cells)
                g = _map(kind, np.random.default_rng(seed))
                ours, nis = _run(kernel, g, feature, layout, seed, steps)
                theirs, nis_ref = _run(reference, g, feature, layout, seed, steps)
                error = _max_error(ours, theirs, nis, nis_ref)
                assert error <= tolerance, (
                    f"kernel {kernel.name!r}: {kind} map, {feature}, {layout} layout differs from the "
                    f"reference by {error:.3g} (tolerance {tolerance:g})"
                )
                cells.append(Conformance(kind, feature, layout, "ok", error))
    return cells


def _max_error(a: FilterState, b: FilterState, nis_a: list[FloatArray], nis_b: list[FloatArray]) -> float:
    def rel(u: FloatArray, v: FloatArray) -> float:
        return float(np.max(np.abs(u - v)) / max(1.0, float(np.max(np.abs(v)))))

    error = rel(a.x, b.x)
    for i in range(a.size):
        error = max(error, rel(member_covariance(a, i), member_covariance(b, i)))
    for u, v in zip(nis_a, nis_b, strict=True):
        error = max(error, rel(u, v))
    return error
