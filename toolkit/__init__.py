"""formation-toolkit: delay-adaptive PDE-backstepping control of 3-D multi-agent formations.

The public entry points, in the order data flows through them::

    design = toolkit.load_design("designs/paper.toml")        # frozen, validated
    kern = toolkit.NetworkKernels(design.u.lam_prime, 51, 50, beta=design.u.target.beta)
    ctrl = toolkit.Controller(design)                         # control law + update law
"""

from .controller import Controller, NumericalOverflow
from .design import Design, DesignError, load_design
from .kernels import KernelError, Kernels, NetworkKernels

__all__ = [
    "load_design",
    "Design",
    "DesignError",
    "Kernels",
    "NetworkKernels",
    "KernelError",
    "Controller",
    "NumericalOverflow",
]
__version__ = "0.1.0"
