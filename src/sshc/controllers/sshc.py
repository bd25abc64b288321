"""The State-Space Hand Controller: the one filter with the features a user picks, as a shell.

:class:`BatchedSSHC` holds B members' state and steps them through the one filter
(:mod:`sshc.estimation.filter`) on a kernel (:mod:`sshc.estimation.kernels`), calling the hooks
of its features (:mod:`sshc.features`) at their points of the step. :class:`SSHController` is a
batch of one with 1-D inputs and outputs. By default both have every feature the project has
found to make the best controller (:func:`default_features`): fault handling, the stall restart
and the push restart; ``features=()`` is the paper's filter alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_positive
from sshc.controllers.base import start_position
from sshc.controllers.inputs import checked_features, checked_inputs, checked_row
from sshc.controllers.recovery import finite_or_kept
from sshc.controllers.stepping import Formed, Stages, feature_step
from sshc.estimation.filter import (
    output_positions,
)
from sshc.estimation.kernels import Kernel, get_kernel
from sshc.estimation.layout import FilterState, initial_filter_state
from sshc.estimation.model import SSHCParams
from sshc.estimation.plan import FilterPlan, filter_plan
from sshc.features.base import HOOKS, Feature, Step, constant_mask
from sshc.features.sets import default_features, describe_features, feature_set
from sshc.synergy.base import SynergyMap

__all__ = ["BatchedSSHC", "SSHController", "default_features", "describe_features", "feature_set"]

# The feature sets are re-exported here: building a controller is where they are asked for.
_DEFAULT: Any = object()


class BatchedSSHC:
    """B State-Space Hand Controllers stepped together on a leading batch axis.

    Parameters
    ----------
    params : SSHCParams or sequence of SSHCParams
        One for all B members, or one per member (they must share the map and the structure).
    size : int
        B (ignored when ``params`` is a sequence).
    features : sequence of features, optional
        The parts to compose with the filter, in the order their hooks run; default
        :func:`default_features`; ``()`` is the filter alone.
    kernel : str or Kernel
        ``"structured"`` (numpy, the default), ``"reference"`` (dense, the oracle), or a kernel object.
    initial_variance : float
        Diagonal of the initial covariance, for position and velocity alike.
    """

    name = "sshc"

    def __init__(
        self,
        params: SSHCParams | Sequence[SSHCParams],
        size: int = 1,
        *,
        features: Sequence[Feature] = _DEFAULT,
        kernel: str | Kernel = "structured",
        initial_variance: float = 1e-4,
    ) -> None:
        if isinstance(params, SSHCParams):
            if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
                raise ValueError(f"size: must be an integer >= 1, got {size!r}")
            members: tuple[SSHCParams, ...] = (params,)
            member_params = np.zeros(int(size), dtype=np.intp)
        else:
            given = tuple(params)
            unique = list(dict.fromkeys(given))
            members = tuple(unique)
            member_params = np.array([unique.index(p) for p in given], dtype=np.intp)
        self.plan: FilterPlan = filter_plan(members)
        self.synergy: SynergyMap = self.plan.synergy
        self.size = int(member_params.shape[0])
        self._member_params = member_params
        self.kernel: Kernel = get_kernel(kernel)
        self.features = checked_features(default_features() if features is _DEFAULT else features)
        self.initial_variance = as_positive("initial_variance", initial_variance)
        # Each hook: the (feature index, bound method) of the features that have it, in feature order.
        self._hooks: dict[str, tuple[tuple[int, Callable[..., Any]], ...]] = {
            hook: tuple(
                (i, getattr(f, hook)) for i, f in enumerate(self.features) if callable(getattr(f, hook, None))
            )
            for hook in HOOKS
        }
        self._screens = bool(self._hooks["screen"])
        self._gates = bool(self._hooks["gate"])
        self._unmasked = constant_mask((self.size,), False)
        fused, held = getattr(self.kernel, "fused_step", None), getattr(self.kernel, "fused_held_step", None)
        self._fused = fused if callable(fused) else None
        self._fused_held = held if callable(held) else None
        self._stages = Stages(
            self.plan,
            self.kernel,
            self._hooks,
            self._fused,
            self._fused_held,
            self._unmasked,
            self._screens,
            self._gates,
        )
        self.reset()

    @property
    def params(self) -> tuple[SSHCParams, ...]:
        """The parameter sets (member ``b`` uses ``params[member_params[b]]``)."""
        return self.plan.params

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.features)

    def reset(self, position: ArrayLike | None = None) -> None:
        """Every member at rest at ``position``: (M,) for all, (B, M) one each, None the box's clip of 0."""
        g, b = self.synergy, self.size
        if position is None or np.ndim(position) == 1:
            p0 = np.tile(start_position(g, position), (b, 1))
        else:
            rows = np.asarray(position, dtype=np.float64)
            if rows.shape != (b, g.n_controls):
                raise ValueError(f"position: expected shape ({g.n_controls},) or {(b, g.n_controls)}")
            p0 = np.stack([start_position(g, row) for row in rows])
        v = self.initial_variance
        self._state = initial_filter_state(
            self.plan,
            p0,
            member_params=self._member_params,
            position_variance=v,
            velocity_variance=v,
            share=self.plan.affine is not None,
        )
        self._feature_states = [f.start(self.plan, p0) for f in self.features]
        self._position = output_positions(self.plan, self._state.x)
        self._formed: Formed | None = None
        self.last_step: Step | None = None

    @property
    def state(self) -> FilterState:
        """The filter's state after the last step."""
        return self._state

    @property
    def position(self) -> FloatArray:
        """The control-space positions (B, M) behind the last joint commands (Eq. 19)."""
        return self._position.copy()

    def feature_state(self, name: str) -> Any:
        """The state of the feature called ``name`` (with anything it defers brought up to date)."""
        for feature, state in zip(self.features, self._feature_states, strict=True):
            if feature.name == name:
                settled = getattr(feature, "settled", None)
                return settled(state) if callable(settled) else state
        raise KeyError(f"no feature named {name!r}; this controller has {list(self.feature_names)}")

    def deferred_work(self) -> int:
        """How much work the features have put off (evidence samples waiting; 0: none)."""
        total = 0
        for feature, state in zip(self.features, self._feature_states, strict=True):
            deferred = getattr(feature, "deferred", None)
            if callable(deferred):
                total += int(deferred(state))
        return total

    def settle(self) -> None:
        """Do the features' deferred work now. The outputs are the same bits whether it is done
        here or when a step needs it; a real-time loop calls this in its idle time, after the
        joint command is sent, so that the step itself rarely does it."""
        for k, feature in enumerate(self.features):
            deferred, settled = getattr(feature, "deferred", None), getattr(feature, "settled", None)
            if callable(deferred) and callable(settled) and deferred(self._feature_states[k]):
                self._feature_states[k] = settled(self._feature_states[k])

    def summary(self) -> dict[str, float]:
        """What the features report (counts of faults handled, restarts), summed over members."""
        out: dict[str, float] = {}
        for feature, state in zip(self.features, self._feature_states, strict=True):
            report = getattr(feature, "summary", None)
            if callable(report):
                out |= report(state)
        return out

    def step(self, feedback: ArrayLike, command: ArrayLike) -> FloatArray:
        """Consume ``p'_f[k]`` (B, N) and ``v_c[k]`` (B, M); return ``p'_c[k]`` (B, N).

        With fault handling, NaN (or None) entries are missing inputs and the output is always
        finite and inside the joint limits. Without it, non-finite inputs raise ``ValueError``.
        Either way a ``ValueError`` leaves the state as it was.
        """
        fb, cmd = checked_inputs(feedback, command, self.size, self.synergy, screened=self._screens)
        return self._stepped(fb, cmd)

    def _stepped(self, fb: FloatArray, cmd: FloatArray) -> FloatArray:
        """:meth:`step` on inputs :func:`~sshc.controllers.inputs.checked_inputs` has passed."""
        plan = self.plan
        if self._fused is not None and not self.features:  # the filter alone: the kernel's whole step
            done = self._fused(plan, self._state, fb, cmd)
            if done is not None:
                new = done.state
                # Its covariance is the memo's, from a step that passed this check in full.
                if not math.isfinite(new.x.sum()):
                    new = finite_or_kept(new, self._state, None, screened=self._screens)
                self._state = new
                self._position = done.position
                return done.joint_command
        step, self._feature_states, self._formed = feature_step(
            self._stages, self._state, self._feature_states, fb, cmd, self._formed
        )
        assert step.position is not None and step.joint_command is not None  # formed by every step
        self._state, self._position = step.state, step.position
        self.last_step = step
        return step.joint_command

    def declare_dead(self, joints: ArrayLike, members: ArrayLike | None = None) -> None:
        """Leave the sensors of ``joints`` out (of ``members``, default all) until declared alive."""
        self._set_alive(joints, members, False)

    def declare_alive(self, joints: ArrayLike, members: ArrayLike | None = None) -> None:
        """Read the sensors of ``joints`` again."""
        self._set_alive(joints, members, True)

    def _set_alive(self, joints: ArrayLike, members: ArrayLike | None, alive: bool) -> None:
        for k, feature in enumerate(self.features):
            declare = getattr(feature, "with_alive", None)
            if callable(declare):
                self._feature_states[k] = declare(self._feature_states[k], joints, members, alive)
                return
        raise ValueError("declare_dead: this controller has no fault handling to leave sensors out")


class SSHController:
    """The SSHC for one hand: :class:`BatchedSSHC` with one member and 1-D inputs and outputs.

    Parameters are those of :class:`BatchedSSHC` (without ``size``). The default is the project's
    best controller (:func:`default_features`); ``features=()`` is the paper's filter alone.

    Examples
    --------
    >>> import numpy as np
    >>> from sshc import SSHController, default_params, paper_synergy
    >>> ctl = SSHController(default_params(paper_synergy(), feedback_variance=0.3))
    >>> ctl.step(np.array([1.0, 1.0, -1.0]), np.array([0.5, 0.0])).shape
    (3,)
    """

    name = "sshc"

    def __init__(
        self,
        params: SSHCParams,
        *,
        features: Sequence[Feature] = _DEFAULT,
        kernel: str | Kernel = "structured",
        initial_variance: float = 1e-4,
    ) -> None:
        if not isinstance(params, SSHCParams):
            raise ValueError(f"params: expected SSHCParams, got {type(params).__name__}")
        self.batch = BatchedSSHC(
            params, 1, features=features, kernel=kernel, initial_variance=initial_variance
        )
        self.params = params
        self.synergy = params.synergy
        self.features = self.batch.features
        self.initial_variance = self.batch.initial_variance

    @property
    def feature_names(self) -> tuple[str, ...]:
        return self.batch.feature_names

    def reset(self, position: ArrayLike | None = None) -> None:
        self.batch.reset(position)

    @property
    def state(self) -> FilterState:
        """The filter's state (a batch of one)."""
        return self.batch.state

    @property
    def position(self) -> FloatArray:
        """Eq. 19's ``p[k+d_c+1]`` (M,), the control-space position behind the last joint command."""
        return self.batch.position[0]

    def feature_state(self, name: str) -> Any:
        return self.batch.feature_state(name)

    def summary(self) -> dict[str, float]:
        return self.batch.summary()

    def deferred_work(self) -> int:
        """See :meth:`BatchedSSHC.deferred_work`."""
        return self.batch.deferred_work()

    def settle(self) -> None:
        """See :meth:`BatchedSSHC.settle`."""
        self.batch.settle()

    def declare_dead(self, joints: ArrayLike) -> None:
        self.batch.declare_dead(joints)

    def declare_alive(self, joints: ArrayLike) -> None:
        self.batch.declare_alive(joints)

    def step(self, feedback: ArrayLike | None, command: ArrayLike | None) -> FloatArray:
        """Consume ``p'_f[k]`` (N,) and ``v_c[k]`` (M,); return ``p'_c[k]`` (N,)."""
        g, batch = self.synergy, self.batch
        rows = checked_row("feedback", feedback, g.n_joints), checked_row("command", command, g.n_controls)
        if batch._screens and rows[0] is not None and rows[1] is not None:
            # float64 rows of the right length: all that checked_inputs asks with fault handling
            return batch._stepped(*rows)[0]
        return batch.step(*rows)[0]

    def batched_copies(self, size: int) -> BatchedSSHC:
        """``size`` copies of this controller at rest, stepped together."""
        return BatchedSSHC(
            self.params,
            size,
            features=self.features,
            kernel=self.batch.kernel,
            initial_variance=self.initial_variance,
        )
