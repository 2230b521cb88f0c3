"""The controller step the simulator calls at every sample: the compiled C (toolkit.codegen, built
once per design into the cache) or, without a C compiler, the uncompiled CasADi Function, with
numpy buffers bound once (`Function.buffer()`, CASADI-NOTES: the call then costs what the C
costs).

The step is the normalised law's (it measures V and the normaliser 1 + N), of the design as the
controller sees it (`controller_design`): what a run varies and the controller never reads (the
true delay, the initial estimate, [simulation], the law) is left out of it, so one compiled step
serves every run of a design.  The simulator applies the run's update law itself, with the
step's own function (`toolkit.control.update.update_estimate`)."""

from __future__ import annotations

import dataclasses
import warnings

import casadi as ca
import numpy as np

from ..codegen.library import compiled_controller
from ..control.controller import Controller
from ..control.evaluate import FIELDS, StepOutput, step_output
from ..exceptions import CompilerWarning
from ..model.design import DelaySpec, Design, SimulationSpec
from ..proof.normalizer import normalizer_weights

__all__ = ["BoundStep", "controller_design", "step_function"]


def controller_design(design: Design) -> Design:
    """The design as the simulator's controller step sees it: delay.true and
    delay.initial_estimate at delay.lower, [simulation] fixed, and the normalised law (its step
    measures V; the run's own law is applied by the simulator).

    Parameters
    ----------
    design : Design
        The design of a run.

    Returns
    -------
    Design
        The same controller (grid, fields, bounds, rho, estimate, functional, scaling) with what
        it does not read normalised: its digest keys the compiled step.
    """
    dl = design.delay
    ts = min(dl.lower, 1.0)
    return design.replace(
        delay=DelaySpec(true=dl.lower, lower=dl.lower, upper=dl.upper, initial_estimate=dl.lower),
        simulation=SimulationSpec(t_end=1.0, sample_time=ts),
        adaptation=dataclasses.replace(design.adaptation, law="normalized"),
    )


def step_function(design: Design, kernels: str, compiled: bool = True) -> tuple[ca.Function, str]:
    """The controller step of a design (`controller_design`) and how it runs.

    Parameters
    ----------
    design : Design
        The design (its true delay, initial estimate, law and [simulation] table do not enter).
    kernels : {"network", "continuum"}
        The kernel family.
    compiled : bool
        Use the compiled C step (built once into the cache) when a C compiler is found.

    Returns
    -------
    (casadi.Function, str)
        The Function `controller_step`, and "compiled" or "mx" (the uncompiled graph).
    """
    cd = controller_design(design)
    if compiled:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            fn = compiled_controller(cd, kernels=kernels)
        fell_back = any(issubclass(w.category, CompilerWarning) for w in caught)
        return fn, "mx" if fell_back else "compiled"
    return Controller(cd, kernels=kernels, weights=normalizer_weights(cd)).function("step"), "mx"


#: Inputs of the step before the safe implementation's filter states (which follow).
_BASE_IN = 9


class BoundStep:
    """controller_step with numpy buffers bound once (Function.buffer(), CASADI-NOTES).

    Parameters
    ----------
    fn : casadi.Function
        A `controller_step` Function (compiled or not); with implementation "safe" its inputs
        and outputs end with the command filter's states (toolkit.control.command_filter).
    M, N, K : int
        Rings, agents per ring and actuator intervals of its design.
    """

    def __init__(self, fn: ca.Function, M: int, N: int, K: int):
        self.fn = fn
        self.buf, self.trigger = fn.buffer()
        self.filter_shapes = [fn.size_in(i) for i in range(_BASE_IN, fn.n_in())]
        shapes_in = [(M, N)] * 3 + [(K, N)] * 4 + [(2, 1), (1, 1)] + self.filter_shapes
        self._flat_in = [np.zeros(r * c) for r, c in shapes_in]
        # column-major views: casadi stores matrices by columns
        self.ins = [a.reshape(c, r).T for a, (r, c) in zip(self._flat_in, shapes_in)]
        for i, a in enumerate(self._flat_in):
            if fn.nnz_in(i) != a.size:
                raise ValueError(f"controller_step input {fn.name_in(i)} is not dense")
            self.buf.set_arg(i, memoryview(a))
        self.outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.names = fn.name_out()
        for i, a in enumerate(self.outs):
            if fn.numel_out(i) != a.size:
                raise ValueError(f"controller_step output {fn.name_out(i)} is not dense")
            self.buf.set_res(i, memoryview(a))

    def __call__(self, pos_u, pos_z, vt_u, vt_z, dhat, Ts, filter_state=None) -> StepOutput:
        """One step: positions (M x N; complex u, real z), actuator modes (K x N, complex),
        dhat[2], Ts and, for "safe", the filter states {field: (2, Nm) complex} (None: zero)
        -> `StepOutput` (copies; with V and the normaliser for a normalised step, the next
        filter states for "safe"); NumericalOverflow if anything is not finite."""
        x, y, z, ur, ui, zr, zi, dh, ts, *q = self.ins
        x[:], y[:], z[:] = pos_u.real, pos_u.imag, pos_z.real
        ur[:], ui[:], zr[:], zi[:] = vt_u.real, vt_u.imag, vt_z.real, vt_z.imag
        dh[:, 0] = dhat
        ts[0, 0] = Ts
        for i, name in enumerate(FIELDS[: len(q) // 2]):
            state = 0.0 if filter_state is None else filter_state[name]
            q[2 * i][:], q[2 * i + 1][:] = np.real(state), np.imag(state)
        self.trigger()
        return step_output(self.outs, self.names)
