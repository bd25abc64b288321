"""A Gymnasium environment around any plant: action = joint command, observation = joint feedback.

:class:`HandEnv` wraps a plant that meets :class:`sshc.plants.contract.Plant` (the paper's
kinematic hand :func:`sshc.paper_hand`, the 20-joint hands of :mod:`sshc.plants.hands`, the MuJoCo
hands of :mod:`sshc.sim`) as a :class:`gymnasium.Env`:

- ``action_space``: a ``Box`` of shape ``(N,)`` spanning the joint limits; one action is one joint
  command ``p'_c[k]`` (the plant's units: normalised on the paper hand, radians on the others);
- ``observation_space``: a ``Box`` of shape ``(N,)``, the joint limits widened by ``obs_margin``
  on both sides; one observation is the plant's joint feedback (noisy and delayed, as a
  controller reads it), clipped into that box;
- reward: ``-mean((actual - target)**2)`` over the joints when a target posture ``(N,)`` is
  given (``actual`` is the plant's true posture after the step), else 0;
- ``terminated`` is always False (a hand has no terminal state); ``truncated`` becomes True
  after ``horizon`` steps.

``reset(seed=s)`` seeds the environment's Generator (``self.np_random``) and restarts the plant
from it, so equal seeds give equal episodes; ``options={"posture": q}`` starts a plant that takes
a ``posture`` keyword (the kinematic and MuJoCo hands) at ``q`` ``(N,)``; ``options={"target": q}``
replaces the target posture for that episode.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from sshc._validate import FloatArray, as_nonnegative_int, as_vector
from sshc.plants.contract import Plant
from sshc.synergy.base import Box

__all__ = ["DEFAULT_HORIZON", "HandEnv", "plant_joint_limits"]

#: Steps per episode before truncation (10 s at the 20 ms sample interval).
DEFAULT_HORIZON = 500


def plant_joint_limits(plant: Plant) -> Box:
    """The joint limits of ``plant``, each of shape ``(N,)``.

    Read from ``plant.joint_range`` (kinematic hands) or from the MuJoCo model's joint ranges
    (``plant.model`` with ``plant.joint_names``). Raises ``ValueError`` if the plant offers neither;
    pass ``joint_limits=`` to :class:`HandEnv` then.
    """
    box = getattr(plant, "joint_range", None)
    if isinstance(box, Box):
        return box
    model = getattr(plant, "model", None)
    names = getattr(plant, "joint_names", None)
    if model is not None and names is not None:
        ranges = np.array([model.jnt_range[model.joint(n).id] for n in names], dtype=np.float64)
        return Box(ranges[:, 0], ranges[:, 1])
    raise ValueError(f"plant: {type(plant).__name__} has no joint_range; pass joint_limits=")


def _limits_of(plant: Plant, joint_limits: Box | None) -> Box:
    box = plant_joint_limits(plant) if joint_limits is None else joint_limits
    if box.dim != plant.n_joints:
        raise ValueError(f"joint_limits: has {box.dim} coordinates, the plant has N={plant.n_joints}")
    if not (np.all(np.isfinite(box.lower)) and np.all(np.isfinite(box.upper))):
        raise ValueError("joint_limits: must be finite")
    return box


def _default_margin(plant: Plant) -> float:
    """Six feedback-noise standard deviations: a reading leaves this band about once in 5e8."""
    return 6.0 * float(getattr(plant, "noise_sd", 0.0))


class HandEnv(gymnasium.Env[FloatArray, FloatArray]):
    """A plant as a Gymnasium environment (see the module docstring for spaces and reward).

    Parameters
    ----------
    plant : Plant
        The hand; the environment owns it from now on (it resets and steps it).
    target : array_like, shape (N,), optional
        Target posture of the reward; ``None`` for a reward of 0.
    horizon : int
        Steps after which an episode is truncated (>= 1).
    joint_limits : Box, optional
        The action box; default :func:`plant_joint_limits`.
    obs_margin : float, optional
        Widening of the observation box on each side, the plant's units; default six feedback
        noise standard deviations (``6 * plant.noise_sd``, 0 for a noiseless plant).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's class attribute)

    def __init__(
        self,
        plant: Plant,
        *,
        target: ArrayLike | None = None,
        horizon: int = DEFAULT_HORIZON,
        joint_limits: Box | None = None,
        obs_margin: float | None = None,
    ) -> None:
        if not isinstance(plant, Plant):
            raise ValueError(f"plant: {type(plant).__name__} does not meet the plant contract")
        self.plant = plant
        self.n_joints = int(plant.n_joints)
        self.joint_limits = _limits_of(plant, joint_limits)
        self.horizon = as_nonnegative_int("horizon", horizon)
        if self.horizon < 1:
            raise ValueError("horizon: must be >= 1 step")
        margin = _default_margin(plant) if obs_margin is None else float(obs_margin)
        if not np.isfinite(margin) or margin < 0:
            raise ValueError(f"obs_margin: must be finite and >= 0, got {obs_margin!r}")
        self.obs_margin = margin
        self.default_target = self._check_target(target)
        self.target = self.default_target
        self.action_space = spaces.Box(
            self.joint_limits.lower.copy(), self.joint_limits.upper.copy(), dtype=np.float64
        )
        self.observation_space = spaces.Box(
            self.joint_limits.lower - margin, self.joint_limits.upper + margin, dtype=np.float64
        )
        self._lower_obs = np.asarray(self.observation_space.low, dtype=np.float64)
        self._upper_obs = np.asarray(self.observation_space.high, dtype=np.float64)
        self._steps = 0

    def _check_target(self, target: ArrayLike | None) -> FloatArray | None:
        return None if target is None else as_vector("target", target, self.n_joints)

    def _observe(self, feedback: FloatArray) -> FloatArray:
        return np.clip(np.asarray(feedback, dtype=np.float64), self._lower_obs, self._upper_obs)

    def reward(self) -> float:
        """``-mean((actual - target)**2)`` for the plant's posture now, or 0 without a target."""
        if self.target is None:
            return 0.0
        return -float(np.mean((self.plant.actual - self.target) ** 2))

    def _info(self) -> dict[str, Any]:
        return {"actual": self.plant.actual, "step": self._steps}

    # -- hooks of the control-space variant ------------------------------------------------
    _option_keys: tuple[str, ...] = ("posture", "target")

    def _start(self, options: dict[str, Any]) -> None:
        """Called at the end of :meth:`reset` with its options (nothing to do here)."""

    def _joint_command(self, action: ArrayLike) -> FloatArray:
        """The joint command ``(N,)`` an action stands for: the action itself."""
        return as_vector("action", action, self.n_joints)

    def _observation(self, feedback: FloatArray) -> FloatArray:
        """The observation of one feedback reading ``(N,)``."""
        return self._observe(feedback)

    # -- gymnasium.Env ------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        """Restart the plant; return ``(observation, info)``.

        ``info`` holds ``"actual"``, the true posture ``(N,)``, and ``"step"``, the step count.
        """
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(self._option_keys))
        if unknown:
            raise ValueError(f"options: unknown keys {unknown}; expected some of {list(self._option_keys)}")
        self.target = self._check_target(opts["target"]) if "target" in opts else self.default_target
        if "posture" in opts:
            posture = as_vector("options['posture']", opts["posture"], self.n_joints)
            feedback = self.plant.reset(seed=self.np_random, posture=posture)  # type: ignore[call-arg]
        else:
            feedback = self.plant.reset(seed=self.np_random)
        self._steps = 0
        self._start(opts)
        return self._observation(feedback), self._info()

    def step(self, action: ArrayLike) -> tuple[FloatArray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply one action; return ``(observation, reward, terminated, truncated, info)``."""
        feedback = self.plant.step(self._joint_command(action))
        self._steps += 1
        return self._observation(feedback), self.reward(), False, self._steps >= self.horizon, self._info()
