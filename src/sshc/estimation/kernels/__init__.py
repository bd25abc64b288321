"""Kernels of the one SSHC filter: the dense reference (the oracle) and the structured numpy one.

Every kernel meets :class:`~sshc.estimation.kernels.base.Kernel` and is checked against the
reference by :func:`~sshc.estimation.kernels.conformance.check_kernel`.
"""

from sshc.estimation.kernels.base import CAPABILITIES, Kernel, Linearisation, Measurement, Posterior, Prior
from sshc.estimation.kernels.reference import ReferenceKernel
from sshc.estimation.kernels.structured import StructuredKernel

__all__ = [
    "CAPABILITIES",
    "KERNELS",
    "Kernel",
    "Linearisation",
    "Measurement",
    "Posterior",
    "Prior",
    "ReferenceKernel",
    "StructuredKernel",
    "get_kernel",
]

#: The kernels by name.
KERNELS: dict[str, type] = {"structured": StructuredKernel, "reference": ReferenceKernel}


def get_kernel(kernel: str | Kernel) -> Kernel:
    """The kernel called ``kernel``, or ``kernel`` itself if it is one (it must say what it supports)."""
    if isinstance(kernel, str):
        if kernel not in KERNELS:
            raise ValueError(f"kernel: must be one of {sorted(KERNELS)}, got {kernel!r}")
        out: Kernel = KERNELS[kernel]()
        return out
    if not (callable(getattr(kernel, "predict", None)) and callable(getattr(kernel, "condition_on", None))):
        raise ValueError(f"kernel: {kernel!r} has no predict and condition_on")
    if not isinstance(getattr(kernel, "supports", None), frozenset):
        raise ValueError(f"kernel: {kernel!r} does not say what it supports (a frozenset 'supports')")
    return kernel
