"""Physics-simulated hands (MuJoCo; the optional ``mujoco`` and ``shadow`` extras).

Importing this package imports nothing heavy: the MPL-like hand's description
(:mod:`sshc.sim.mpl_params`) and model builder (:mod:`sshc.sim.mpl_model`), the plant
(:mod:`sshc.sim.plant`), the Shadow hand (:mod:`sshc.sim.shadow`), the control spaces
(:mod:`sshc.sim.synergies`), the hands' setups (:mod:`sshc.sim.setups`), the grasp scenarios
(:mod:`sshc.sim.scenarios`), the closed loop (:mod:`sshc.sim.runs`), their metrics
(:mod:`sshc.sim.metrics`), the study (:mod:`sshc.sim.experiments`) and headless rendering
(:mod:`sshc.sim.render`) import ``mujoco`` only inside the functions that need it.
"""

from __future__ import annotations

__all__: list[str] = []
