"""The controller's Functions as the code generator sees them: the uncompiled Function of each
variant (`controller_function`, the reference), the one handed to CasADi's CodeGenerator
(`generated_function`: C loops, toolkit.codegen.backend), example inputs, and what each input and
output means (for the generated README)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..control.backend import GRAPH
from ..control.command_filter import state_arguments
from ..control.controller import FUNCTIONS, Controller
from ..exceptions import CodegenError
from ..model.design import Design
from ..proof.normalizer import normalizer_weights
from .backend import C
from .ckarrays import STACK_DOUBLES_PER_CLASS
from .cupdate import EXTRA_STACK_DOUBLES, STACK_DOUBLES_PER_MODE

__all__ = [
    "FUNCTIONS",
    "controller",
    "controller_function",
    "describe",
    "example_inputs",
    "function_name",
    "generated_function",
    "stack_bytes",
    "summary",
]

_IO_DOC = {
    "x": "measured x of every agent (real part of u), rings 0..M-1 including both leader rings",
    "y": "measured y of every agent (imaginary part of u)",
    "z": "measured z of every agent",
    "vt_u_re": "actuator state of u in angular modes: row k holds the modal value Phi_u applied "
    "D (1 - tau_k) ago, tau_k = k/K, k = 0..K-1 (real part)",
    "vt_u_im": "the same, imaginary part",
    "vt_z_re": "actuator state of z in angular modes, as vt_u (real part)",
    "vt_z_im": "the same, imaginary part",
    "dhat": "delay estimates [Dh_u, Dh_z] (equal for a shared estimate), in [D_lo, D_hi]",
    "Ts": "sample time: the update law is integrated over Ts (0 < Ts <= D_lo)",
    "U_u_re": "control of the u-leaders at s = 1, agent j (real part; added to the profile g, "
    "arrives after the delay)",
    "U_u_im": "the same, imaginary part",
    "U_z": "control of the z-leaders at s = 1, agent j",
    "Phi_u_re": "modal actuator value Phi_n of u (append to the actuator history; real part)",
    "Phi_u_im": "the same, imaginary part",
    "Phi_z_re": "modal actuator value Phi_n of z (real part)",
    "Phi_z_im": "the same, imaginary part",
    "tau": "update-law drive [tau_u, tau_z] (equ-tau)",
    "dhat_next": "estimates after one projected update step, clipped to [D_lo, D_hi] (equ-law1)-(equ-law2)",
    "V": "the Lyapunov functional [V_u, V_z] the normalised law divides by (docs/adaptation.md)",
    "normaliser": "1 + N of each estimate: the update law's drive divided by it (N = V/Dh or V)",
    "q_u_re": "implementation \"safe\": the command filter's two states per computed angular mode of u, "
    "rows q1, q2 (real part; zero before the first sample; the previous step's q_u_re_next)",
    "q_u_im": "the same, imaginary part",
    "q_z_re": "the command filter's states of z, modes n = 0..N/2 (real part)",
    "q_z_im": "the same, imaginary part",
    "q_u_re_next": "the command filter's states for the next sample (pass them back as q_u_re)",
    "q_u_im_next": "the same, imaginary part",
    "q_z_re_next": "the same for z (pass back as q_z_re)",
    "q_z_im_next": "the same, imaginary part",
}
_GAIN_DOC = {
    "G1w": "ring-sum gain of {f} per ring (zero on the leader rings): Phi_n takes cg_n DFT_n of "
    "G1w^T ({f} - formation)",
    "cg": "gain of the ring sum's angular mode n (numpy FFT order{half})",
    "W": "gain of the actuator history: Phi_n takes sum_k W[k, n] vt_{f}(tau_k)",
}


def describe(name: str) -> str:
    """The README's description of an input or output, gains included (`Controller.gain_layout`)."""
    if name in _IO_DOC:
        return _IO_DOC[name]
    key, field, part = name.split("_")
    half = ", modes 0..N/2 of the real field" if field == "z" else ""
    text = _GAIN_DOC[key].format(f=field, half=half)
    return f"{text} ({'real' if part == 're' else 'imaginary'} part; from controller_gains at the current Dh)"


_CONTROLLERS: dict = {}


def controller(design: Design, kernels: str) -> Controller:
    """One Controller per (design digest, kernel family), the last eight kept; under the normalised
    law with the weights b1, b2 of the proof's gains optimum (`toolkit.proof.normalizer_weights`)."""
    key = (design.digest(), kernels)
    if key not in _CONTROLLERS:
        if len(_CONTROLLERS) >= 8:
            _CONTROLLERS.pop(next(iter(_CONTROLLERS)))
        weights = normalizer_weights(design) if design.adaptation.law == "normalized" else None
        _CONTROLLERS[key] = Controller(design, kernels=kernels, weights=weights)
    return _CONTROLLERS[key]


def summary(function: str, design: Design) -> str:
    """What the generated function computes, for its README."""
    if function == "law_fixed":
        dh = design.delay.initial_estimate
        return f"control law for a known delay, its kernels fixed at Dh = {dh:g} (delay.initial_estimate)"
    if function == "step" and design.adaptation.law == "normalized":
        ad = design.adaptation
        return (f"controller step (control law and the normalised update law: tau / (1 + N), N = {ad.scaling} of the "
                f"{ad.functional} Lyapunov functional)")
    return {
        "step": "controller step (control law and update law)",
        "law": "control law",
        "gains": "gains of the control law at the current delay estimate",
        "law_gains": "control law from gains computed beforehand (controller_gains)",
    }[function]


def function_name(function: str) -> str:
    """The Function name of a variant key (`FUNCTIONS`); CodegenError naming "function" else."""
    if function not in FUNCTIONS:
        raise CodegenError("function", f"must be one of {sorted(FUNCTIONS)}, got {function!r}")
    return FUNCTIONS[function]


def controller_function(design: Design, kernels: str = "network", function: str = "step") -> ca.Function:
    """The uncompiled CasADi Function `controller_step` (`control_law` for function="law",
    `controller_gains` for "gains", `control_law_gains` for "law_gains", `control_law_fixed` for
    "law_fixed": gains at delay.initial_estimate), with the same name and signature as the
    compiled library."""
    function_name(function)
    return controller(design, kernels).function(function, GRAPH)


def stack_bytes(c: Controller) -> int:
    """The largest local arrays of the toolkit's loops: the update tail's per mode (with the
    functional's sums under the normalised law), the node sweep's per angular class, over the
    fields."""
    ad = c.design.adaptation
    tail = STACK_DOUBLES_PER_MODE + EXTRA_STACK_DOUBLES[ad.functional if ad.law == "normalized" else None]
    per_field = (max(tail * law.Nm, STACK_DOUBLES_PER_CLASS * len(law.class_modes)) for law in c.laws.values())
    return 8 * max(per_field)


def generated_function(design: Design, kernels: str, function: str) -> ca.Function:
    """The Function handed to CasADi's CodeGenerator: `controller_function`'s, built with the code
    generator's backend (toolkit.codegen.backend.C: the law's reductions, the update law and the
    products as C loops; same name, signature and arithmetic)."""
    function_name(function)
    return controller(design, kernels).function(function, C)


def example_inputs(design: Design, kernels: str = "network", function: str = "step", seed: int = 0) -> list:
    """Valid inputs near the formation (positions perturbed by 1%, actuator states small),
    dhat = the design's initial estimate, Ts = its sample time, gains = controller_gains at that
    dhat, and for a "safe" step small command-filter states: the `make run` example."""
    c = controller(design, kernels)
    rng = np.random.default_rng(seed)
    M, N, K = design.grid.M, design.grid.N, c.K
    fu, fz = c.laws["u"].formation, c.laws["z"].formation
    scale = 0.01 * max(1.0, float(np.max(np.abs(fu))), float(np.max(np.abs(fz))))
    x = fu.real + scale * rng.standard_normal((M, N))
    y = fu.imag + scale * rng.standard_normal((M, N))
    z = fz.real + scale * rng.standard_normal((M, N))
    vu = c.actuator_modes(scale * (rng.standard_normal((K, N)) + 1j * rng.standard_normal((K, N))))
    vz = c.actuator_modes(scale * rng.standard_normal((K, N)))
    dhat = np.full(2, design.delay.initial_estimate)
    args = [x, y, z, vu.real, vu.imag, vz.real, vz.imag, dhat]
    if function == "gains":
        return [ca.DM(dhat)]
    if function in ("law_fixed", "law_gains"):
        args.pop()
    if function == "law_gains":
        args += [np.asarray(g) for g in c.function("gains").call([ca.DM(dhat)])]
    if function == "step":
        args.append(np.array(design.simulation.sample_time))
        if design.control.implementation == "safe":
            state = {name: scale * (rng.standard_normal((2, law.Nm)) + 1j * rng.standard_normal((2, law.Nm)))
                     for name, law in c.laws.items()}
            args += state_arguments(c.laws, "safe", state)
    return [ca.DM(a) for a in args]
