"""The certification layer: batch certificates of designs (`formation certify`), composing every
layer below it: the conditioning and the proof's constants, the loop as implemented, simulations,
the empirical region of attraction and the generated C.  Per design: certificate.json, report.html
and figures; per batch: index.json, index.html, and for a sweep results.nc and a verdict map
(docs/certification.md)."""

from .batch import BatchResult, run_batch
from .certificate import SCHEMA_VERSION, Certificate, certify_design, write_certificate
from .engines import Engine
from .section import CertifySettings, Section
from .sweep import Member, Sweep, expand_inputs, load_sweep

__all__ = [
    "SCHEMA_VERSION",
    "BatchResult",
    "Certificate",
    "CertifySettings",
    "Engine",
    "Member",
    "Section",
    "Sweep",
    "certify_design",
    "expand_inputs",
    "load_sweep",
    "run_batch",
    "write_certificate",
]
