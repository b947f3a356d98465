"""Order reduction of flexarm models: Galerkin truncation (TGM) and approximate inertial manifolds (AIM).

A reductor's ``reduce(model)`` returns a model with the same simulation interface as the full one
(``rhs``, ``joints``, ``coordinates``, ...), so :func:`flexarm.simulate` does not know or care that it
is reduced; outputs are reconstructed in the coordinates of the full model (all N modes).

Partition of each flexible link's modal coordinates: slow s = modes 1..k (states), fast r = k+1..N.

``TGM(keep=k)``
    drop r (r ≡ 0): the k-mode model.
``AIM(keep=k, of=N, variant="steady")``
    slave r to the slow state on the steady manifold: with r̈ = ṙ = 0 the joint/slow rows and the
    fast rows of the full equations are solved together at every right-hand-side evaluation,

        M_aa(q) ä + h_a(q, q̇) = B_a τ,        M_ra(q) ä + K_rr r + n_r(q, q̇) = 0,

    q = (a, r), q̇ = (ȧ, 0), n_r = h_r − K_rr r (the nonlinear and coupling terms). The pair is made
    consistent by Newton's method on r with the exact Jacobian of the fast rows, warm-started from
    the previous evaluation (:mod:`flexarm.equations.dynamics`); about one evaluation of the full
    equations per right-hand side.
``AIM(..., variant="euler", tau=δ)``
    Euler–Galerkin manifold: r from one implicit Euler step of length δ from rest, i.e. the fast rows
    with r̈ = r/δ², ṙ = r/δ:  (M_rr/δ² + D_rr/δ + K_rr) r = −M_ra ä − n_r. δ → ∞ gives the steady
    manifold; the default δ is the period of mode k+1.
``AIM(..., variant="postprocessed")``
    integrate TGM(k) and evaluate r on the steady manifold only at the output times
    (post-processed Galerkin, García-Archilla–Novo–Titi).
"""

from __future__ import annotations

from .reductors import AIM, REDUCTORS, TGM, AIMModel, ReducedModel, TGMModel, reduce

__all__ = ["TGM", "AIM", "reduce", "REDUCTORS", "ReducedModel", "TGMModel", "AIMModel"]
