"""Independent validation of flexarm against a nonlinear finite-element peer (Exudyn).

:mod:`flexarm.validation.exudyn_peer` builds the same planar arm in Exudyn (ANCF cable elements
clamped to rigid hub bodies, revolute joints, joint torques as equal and opposite torques) and
compares it with flexarm's assumed-mode model; see ``docs/validation.md``.
"""

from .exudyn_peer import (
    Comparison,
    PeerResult,
    compare,
    compare_scenario,
    convergence_study,
    peer_simulate,
    peer_from_scenario,
)

__all__ = [
    "Comparison",
    "PeerResult",
    "compare",
    "compare_scenario",
    "convergence_study",
    "peer_simulate",
    "peer_from_scenario",
]
