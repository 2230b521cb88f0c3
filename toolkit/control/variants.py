"""The controller's variants by key (`FUNCTIONS`), and those through the control law's gains as
the `Controller` builds them (a mixin of `toolkit.control.controller.Controller`): the gains at Dh
(`controller_gains`), the law from gains passed in (`control_law_gains`) and the law with its
gains fixed at one Dh (`control_law_fixed`).  The gains are `toolkit.control.law.gains`
(equ-controller solved once); SPEC section 5."""

from __future__ import annotations

from functools import cached_property

import casadi as ca

from ..numerics.cx import Cx
from . import law as _law
from .backend import GRAPH, GraphBackend
from .fieldgraph import law_modes

__all__ = ["FUNCTIONS", "LAW_INPUTS", "LAW_OUTPUTS", "GainVariants"]

#: The controller's variants, by key: the full step (control law and projected update law), the
#: control law alone (kernels recomputed from Dh), the law's gains at Dh, the law from those
#: gains, and the law with its gains fixed at one Dh.  Values: the Functions' names.
FUNCTIONS = {
    "step": "controller_step",
    "law": "control_law",
    "gains": "controller_gains",
    "law_gains": "control_law_gains",
    "law_fixed": "control_law_fixed",
}

#: Inputs (without dhat) and outputs of every control-law Function.
LAW_INPUTS = ["x", "y", "z", "vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im"]
LAW_OUTPUTS = ["U_u_re", "U_u_im", "U_z", "Phi_u_re", "Phi_u_im", "Phi_z_re", "Phi_z_im"]


class GainVariants:
    """The Functions of the law through its gains; the Controller supplies `laws`, `function`,
    `_inputs` and `_positions`."""

    def _symbolic_gains(self, backend: GraphBackend = GRAPH) -> tuple[ca.MX, dict]:
        """(dhat[2], {field: `law.gains` at dhat[i]}): the graph of the gains, built once per
        backend, for `gain_layout` and the gains Function."""
        cache = self.__dict__.setdefault("_gain_graphs", {})
        if backend.name not in cache:
            dhat = ca.MX.sym("dhat", 2)
            laws = enumerate(self.laws.items())
            cache[backend.name] = dhat, {
                name: _law.gains(law, backend.kernel_arrays(law, dhat[i]), dhat[i]) for i, (name, law) in laws
            }
        return cache[backend.name]

    @cached_property
    def gain_layout(self) -> tuple[tuple[str, str, str, tuple[int, int]], ...]:
        """The gains of the control law as the generated code passes them: (field, array, part,
        shape) for every part of `law.gains` that is not zero for every Dh (Im is absent
        for real kernels), fields u then z, arrays G1w, cg, W, parts re then im."""
        _, gains = self._symbolic_gains()
        return tuple(
            (name, key, part, x.shape)
            for name, arrays in gains.items()
            for key, val in arrays.items()
            for part, x in (("re", val.re), ("im", val.im))
            if x is not None
        )

    @staticmethod
    def gain_names(layout) -> list[str]:
        """Input names of the gains.

        Parameters
        ----------
        layout : tuple
            `gain_layout` (or a part of it).

        Returns
        -------
        list of str
            G1w_u_re, ... in layout order.
        """
        return [f"{key}_{name}_{part}" for name, key, part, _ in layout]

    def _gains_from_parts(self, parts) -> dict:
        """{field: {array: Cx}} from the flat parts in `gain_layout` order."""
        gains: dict = {name: {} for name in self.laws}
        for (name, key, part, _), x in zip(self.gain_layout, parts):
            c = gains[name].setdefault(key, Cx(None, None))
            setattr(c, part, x)
        return gains

    def _gains(self, backend: GraphBackend) -> ca.Function:
        """controller_gains(dhat[2]) -> the control law's gains at Dh (`gain_layout`: G1w, cg, W
        of u, then of z): everything of the law that depends on Dh.  `control_law_gains` with
        these gains is the control law at Dh; computing them once per new Dh (after the update,
        before the next sample) takes the kernels off the sample's critical path."""
        dhat, gains = self._symbolic_gains(backend)
        outs = [getattr(gains[name][key], part) for name, key, part, _ in self.gain_layout]
        outs = backend.finish([dhat], outs)
        return ca.Function(FUNCTIONS["gains"], [dhat], outs, ["dhat"], self.gain_names(self.gain_layout))

    def _law_from_gains(self, gains: dict, backend: GraphBackend):
        """Symbolic inputs (x, y, z, vt_*) and the outputs U, Phi of the law from the gains
        {field: {array: Cx}} (constants or symbols)."""
        x, y, z, a, b, c, d, _, _ = self._inputs()
        pos, th = self._positions(x, y, z), {"u": Cx(a, b), "z": Cx(c, d)}
        outs = {name: law_modes(law, pos[name], th[name], gains[name], backend) for name, law in self.laws.items()}
        (_, Pu, Uu), (_, Pz, Uz) = outs["u"], outs["z"]
        return [x, y, z, a, b, c, d], [*Uu.parts(), Uz.parts()[0], *Pu.parts(), *Pz.parts()]

    def _law_gains(self, backend: GraphBackend) -> ca.Function:
        """control_law_gains(x, y, z, vt_*, *gains) -> U and Phi: the control law from gains
        computed beforehand by the gains Function (at the current Dh); the same outputs as the
        law at that Dh, without computing a kernel."""
        names = self.gain_names(self.gain_layout)
        syms = [ca.MX.sym(n, *shape) for n, (*_, shape) in zip(names, self.gain_layout)]
        ins, outs = self._law_from_gains(self._gains_from_parts(syms), backend)
        outs = backend.finish(ins + syms, outs)
        return ca.Function(FUNCTIONS["law_gains"], ins + syms, outs, LAW_INPUTS + names, LAW_OUTPUTS)

    def _law_fixed(self, backend: GraphBackend, dhat: float) -> ca.Function:
        """control_law_fixed(x, y, z, vt_*) -> U and Phi: the control law with its gains computed
        once, at dhat, for operation with a known delay (Dh constant); the gains are constants
        of the generated code."""
        values = [ca.DM(v) for v in self.function("gains").call([ca.DM([dhat, dhat])])]
        ins, outs = self._law_from_gains(self._gains_from_parts(values), backend)
        outs = backend.finish(ins, outs)
        return ca.Function(FUNCTIONS["law_fixed"], ins, outs, LAW_INPUTS, LAW_OUTPUTS)
