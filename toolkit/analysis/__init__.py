"""The analysis of the loop as implemented (docs/robustness.md): for a fixed delay estimate the
sampled loop is, per field and angular mode, a discrete-time linear system; this layer builds it
(`timing`: where the loop reads its delay line; `loopmodel`, `lagloop`: the per-mode models),
computes its spectral radius by the argument principle (`winding`, `spectral`), the point
certificate over both fields (`certificate`), the margins with the loop broken at the actuator
(`margins`), the robustness map over (true D, Dh) (`robustness`) and their figures (`figures`).
Beside the simulator, independent of it: both read the hold rules of toolkit.numerics.hold."""

from .certificate import SampledLoopCertificate, sampled_loop_certificate
from .margins import ModeMargins, mode_margins
from .robustness import RobustnessMap, robustness_map

__all__ = [
    "ModeMargins",
    "RobustnessMap",
    "SampledLoopCertificate",
    "mode_margins",
    "robustness_map",
    "sampled_loop_certificate",
]
