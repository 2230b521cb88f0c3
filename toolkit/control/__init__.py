"""The control layer: the control law (equ-controller) and the update law (equ-law1)-(equ-law2)
of both fields as CasADi Functions (`Controller`), built from one field's static data
(`field.FieldLaw`), its kernel arrays at Dh (`arrays`), the law and its gains (`law`), the update
law's h, P1, tau (`update`), the Lyapunov functional the normalised law divides by (`functional`), the angular transforms (`fourier`) and discrete operators
(`operators`, `reductions`), through a backend (`backend`: the plain graph; the code generator
brings its own).  Depends on the kernels, model and numerics layers; knows nothing of C."""

from .backend import GRAPH, GraphBackend
from .controller import FUNCTIONS, KERNEL_FAMILIES, Controller
from .evaluate import FieldEvaluation, StepOutput
from .field import FieldLaw
from .functional import NormalizerWeights
from .update import projection

__all__ = [
    "FUNCTIONS",
    "GRAPH",
    "KERNEL_FAMILIES",
    "Controller",
    "FieldEvaluation",
    "FieldLaw",
    "GraphBackend",
    "NormalizerWeights",
    "StepOutput",
    "projection",
]
