"""The controller step the simulator calls at every sample: the compiled C (toolkit.codegen, built
once per design into the cache) or, without a C compiler, the uncompiled CasADi Function, with
numpy buffers bound once (`Function.buffer()`, CASADI-NOTES: the call then costs what the C
costs)."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from ..codegen.library import compiled_controller
from ..control.command_filter import next_states
from ..control.controller import Controller
from ..control.evaluate import FIELDS, StepOutput, check_finite
from ..exceptions import CompilerWarning
from ..model.design import Design

__all__ = ["BoundStep", "step_function"]


def step_function(design: Design, kernels: str, compiled: bool = True) -> tuple[ca.Function, str]:
    """The controller step of a design and how it runs.

    Parameters
    ----------
    design : Design
        The design (its [simulation] table does not enter the controller).
    kernels : {"network", "continuum"}
        The kernel family.
    compiled : bool
        Use the compiled C step (built once into the cache) when a C compiler is found.

    Returns
    -------
    (casadi.Function, str)
        The Function `controller_step`, and "compiled" or "mx" (the uncompiled graph).
    """
    if compiled:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            fn = compiled_controller(design, kernels=kernels)
        fell_back = any(issubclass(w.category, CompilerWarning) for w in caught)
        return fn, "mx" if fell_back else "compiled"
    return Controller(design, kernels=kernels).function("step"), "mx"


#: Inputs and outputs of the step before the safe implementation's filter states (which follow).
_BASE_IN, _BASE_OUT = 9, 9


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
        for i, a in enumerate(self.outs):
            if fn.numel_out(i) != a.size:
                raise ValueError(f"controller_step output {fn.name_out(i)} is not dense")
            self.buf.set_res(i, memoryview(a))

    def __call__(self, pos_u, pos_z, vt_u, vt_z, dhat, Ts, filter_state=None) -> StepOutput:
        """One step: positions (M x N; complex u, real z), actuator modes (K x N, complex),
        dhat[2], Ts and, for "safe", the filter states {field: (2, Nm) complex} (None: zero)
        -> `StepOutput` (copies); NumericalOverflow if anything is not finite."""
        x, y, z, ur, ui, zr, zi, dh, ts, *q = self.ins
        x[:], y[:], z[:] = pos_u.real, pos_u.imag, pos_z.real
        ur[:], ui[:], zr[:], zi[:] = vt_u.real, vt_u.imag, vt_z.real, vt_z.imag
        dh[:, 0] = dhat
        ts[0, 0] = Ts
        for i, name in enumerate(FIELDS[: len(q) // 2]):
            state = 0.0 if filter_state is None else filter_state[name]
            q[2 * i][:], q[2 * i + 1][:] = np.real(state), np.imag(state)
        self.trigger()
        o = self.outs
        nxt = next_states(dict.fromkeys(FIELDS), "safe", o[_BASE_OUT:]) if q else None
        out = StepOutput(
            U={"u": o[0] + 1j * o[1], "z": o[2].copy()},
            Phi={"u": o[3] + 1j * o[4], "z": o[5] + 1j * o[6]},
            tau={"u": float(o[7][0]), "z": float(o[7][1])},
            dhat_next={"u": float(o[8][0]), "z": float(o[8][1])},
            filter_next=nxt,
        )
        filt = {f"filter state {name}": v for name, v in (nxt or {}).items()}
        check_finite({"U": out.U, "Phi": out.Phi, "tau": out.tau, "dhat_next": out.dhat_next, **filt})
        return out
