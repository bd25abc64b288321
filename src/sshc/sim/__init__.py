"""Physics-simulated hands (MuJoCo; the optional ``mujoco`` extra).

Importing this package imports nothing heavy: the model builder
(:mod:`sshc.sim.mpl_model`), the plant (:mod:`sshc.sim.plant`) and the scenarios
(:mod:`sshc.sim.scenarios`) import ``mujoco`` only inside the functions that need it.
"""

from __future__ import annotations

__all__: list[str] = []
