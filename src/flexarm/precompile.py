"""Compile flexarm's numba kernels into the on-disk cache: ``python -m flexarm.precompile``.

Run once after installing (``make install`` does): it runs a tiny arm through every compiled function —
the kernel for real and complex states, the model's evaluation (AIM manifold included), the geometry
and energy series, the torque laws, and the one integration loop (explicit pairs, Rodas4, the switch of
``auto``) and the loop over many runs of the batched environment — so that no later run compiles.

The large compiled functions call one another through their native symbols (:func:`flexarm.compiled.native`),
so each is optimized once; but a caller is typed against its callee's compiled code, so a callee compiles
before its callers. Two processes share the work in two stages, each process's list in that order:

1. the real kernel, the AIM's kernel solve, the model's evaluation that calls them and the torque laws; beside
   them the MPC's condensing (which calls no kernel), then the complex-step kernel and its Jacobian and frames;
2. the loop's trial steps (explicit, dense output, Rosenbrock), then the loop; beside them the loop's other
   callees (the system Jacobian, the divergence location, the end of an accepted step, ∂ż/∂t), then what calls
   no loop: the slaved coordinates of output rows, the energy, point and deflection series, the batched loop's
   typed list of runs, the torque of a run, the real frames, and the batched loop itself, which calls the loop
   through its address.

A part that needs a function the other process has not cached yet compiles it too (numba finds no cache entry):
the order keeps that to the beam's small link sums. Loading the cache afterwards takes well under a second.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import NamedTuple

import numpy as np

PARTS = ("kernel", "complex", "loop", "helpers", "series", "lists", "batch")
#: the torque of the runs that compile the loop: the loop's part and :func:`_loop_helpers` must pass the loop's
#: callees the same law type
LAW = ("0.1*step(0.005 - t)", "0.05")


def _model():
    from .description import Arm, FlexibleLink, RigidLink
    from .equations.model import Model

    arm = Arm(links=(RigidLink(length=0.3, mass=0.5, com=0.15, inertia=0.02, tip_mass=0.2),
                     FlexibleLink(length=0.3, mass_per_length=0.5, EI=20.0, modes=3, tip_mass=0.1,
                                  kelvin_voigt=1e-3)))
    return Model(arm)


def _laws() -> None:
    """The torque laws' programs, which call no kernel."""
    from .inputs import laws
    from .inputs.torques import ExpressionTorque

    law = laws.compile_law(ExpressionTorque(list(LAW)), 2)
    stack, out = np.zeros(laws.stack_size(law)), np.zeros(2)
    laws.torque(0.0, np.zeros(2), np.zeros(2), law, stack, out)
    laws.torque_rate(0.0, np.zeros(2), np.zeros(2), law, stack, out)


def _condensing() -> None:
    """The MPC's condensing, which calls no kernel."""
    from .control.mpc import condense

    N, ns, nx, nu, nt, nb = 2, 3, 1, 1, 1, 2  # the condensing's array shapes: N, ns, nx, nu, nt, blocks
    condense(np.tile(np.eye(ns), (N, 1, 1)), np.ones((N, ns, nx + nu + 1)), np.zeros((N, nt)),
             np.zeros((N, nt, ns + nu)), np.zeros((N, nx)), np.ones((N + 1, nx, nx)), np.zeros((N + 1, nx)),
             np.ones(nu), np.zeros((N, nu)), np.arange(N, dtype=np.int64), 0, np.zeros((N, ns, nx + nu + 1)),
             np.zeros((N + 1, nx, nb)), np.zeros((N + 1, nx)), np.zeros((nb, nb)), np.zeros(nb),
             np.zeros((N * nt, nb)), np.zeros(N * nt))


def _compile_like(fn, *args) -> None:
    """Compile ``fn`` for the numba types of the example ``args`` (as its callers pass them), without running it;
    a :class:`Ref` stands for :func:`~flexarm.compiled.by_ref` of its value, a numba type for itself."""
    fn.compile(tuple(_numba_type(a) for a in args))


def _numba_type(a):
    from numba import typeof, types

    if isinstance(a, types.Type):
        return a
    return types.CPointer(typeof(a.value)) if isinstance(a, Ref) else typeof(a)


class Ref(NamedTuple):
    """An example argument of :func:`_compile_like` that the callers pass by reference."""

    value: tuple


def _loop_run(model):
    """A run of the compiled loop as the loop's part compiles it (``auto``: both methods' data), the type of the
    references the loop makes for the evaluations, (form, ws) and (law,), and the loop's own references, (mth, tol,
    law) and the run's (buf, carry, form, ws), which the trial steps take."""
    from numba import typeof, types

    from .equations import dynamics as dy
    from .inputs import laws
    from .inputs.torques import ExpressionTorque
    from .simulation import integrators as ig

    law = laws.compile_law(ExpressionTorque(list(LAW)), 2)
    run = ig.CompiledRun(model.form, dy.scratch(model.form), law, "auto", np.zeros(model.n_state + 2), 0.0,
                         rtol=1e-6, atol=1e-9, t_eval=np.zeros(3), ratio=1.0)
    refs = types.Tuple((types.CPointer(typeof((run.form, run.ws))), types.CPointer(typeof((run.law,)))))
    return run, refs, (Ref((run.method, run.tol, run.law)), Ref(run.parts))


def _loop_helpers(model) -> None:
    """The loop's callees that its own part does not compile first (the system Jacobian with its finite
    differences, ∂ż/∂t, the divergence location, the end of an accepted step), compiled for the types the loop
    passes them, so that the loop, compiled meanwhile in another process, finds them in the cache."""
    from .simulation import integrators as ig
    from .equations import dynamics as dy

    run, _, _ = _loop_run(model)
    z, s, row, parts = run.carry.z, run.carry.s, run.buf.tmp[0], (run.form, run.law, run.buf, run.ws)
    _compile_like(ig._system_jacobian, 0.0, z, *parts, True)
    _compile_like(ig._time_derivative, 0.0, z, *parts)
    _compile_like(ig._locate_divergence, 0.0, 0.0, z, z, row, row, 0.0, 0.0, *parts, s)
    _compile_like(dy.end_step, Ref((run.form, run.ws)), 0.0, True)


def _loop_trials(model) -> None:
    """The loop's trial steps (the explicit pair's, its dense output, the Rosenbrock step), compiled for the types
    the loop passes them, before the loop itself."""
    from .simulation import integrators as ig

    run, refs, (shared, own) = _loop_run(model)
    z, f, s = run.carry.z, run.carry.f, run.carry.s
    _compile_like(ig._explicit_trial, 0.0, 0.0, 0.0, z, f, shared, own, refs, s)
    _compile_like(ig._dense_explicit, 0.0, 0.0, 0.0, 0.0, 0, z, f, shared, own, refs, s)
    _compile_like(ig._rodas_trial, 0.0, 0.0, 0.0, z, f, shared, own, refs, s)


def compile_part(part: str) -> None:
    """Compile one part: "kernel" (the real kernel, the AIM's kernel solve, the model's evaluation, the torque
    laws), "complex" (the MPC's condensing, then the complex-step kernel, Jacobian and geometry), "loop" (the
    loop's trial steps, then the integration loop and what calls it), "helpers" (:func:`_loop_helpers`), "series"
    (the slaved coordinates of output rows, the real kernel's energy, point and deflection series), "lists" (the
    typed list of runs of the batched loop, a run's torque, the real frames) or "batch" (the loop over many runs,
    :func:`~flexarm.simulation.integrators.advance_batch`, and the lists)."""
    model = _model()
    nq = model.n_q
    q = np.zeros(nq)
    if part == "complex":
        from .equations import kernel as kn

        _condensing()
        kn.forces_c(q.astype(complex), q.astype(complex), model.form.kd, kn.work(model.form.kd, np.complex128))
        model.state_jacobian(np.zeros(2 * nq), np.zeros(model.n_joints))
        model.frames(q.astype(complex))
    elif part == "kernel":
        from .equations import dynamics as dy
        from .reduction import AIM

        model.mass_matrix(q)  # the real kernel (and the beam's link sums, which the AIM's solve calls too)
        aim = AIM(1).reduce(model)
        ws = dy.scratch(aim.form)
        _compile_like(dy._slow_and_fast, Ref((aim.form, ws)), ws.sv[0], ws.rv[1])  # as the evaluation passes it
        for m in (model, aim):
            m.rhs(0.0, np.zeros(m.n_state), np.zeros(m.n_joints))
            m.divergence_margin(np.zeros(m.n_state))
        _laws()
    elif part == "series":
        from .reduction import AIM

        aim = AIM(1).reduce(model)
        aim.coordinates(np.zeros(aim.n_state))
        model.energies(np.zeros((1, nq)), np.zeros((1, nq)))
        model.points(q, [(2, 0.1)])
        model.deflection(q, 2, [0.1])
    elif part == "helpers":
        _loop_helpers(model)
    elif part in ("lists", "batch"):  # the batched environment's runs (FlexibleArmVectorEnv), then its loop
        from .equations import dynamics as dy
        from .inputs import laws
        from .inputs.torques import HeldTorque
        from .reduction import AIM
        from .simulation import integrators as ig

        m = AIM(1).reduce(model)
        run = ig.CompiledRun(m.form, dy.scratch(m.form), laws.compile_law(HeldTorque(2), 2), "RK45-compiled",
                             np.zeros(m.n_state + 2), 0.0, rtol=1e-6, atol=1e-9, t_eval=np.zeros(1))
        runs = ig.new_runs(run.parts, 2)  # (the typed list's code: it calls no loop)
        ig.set_run(runs, 1, run.parts)
        if part == "lists":  # and two small functions that call no loop either, which the loop's part compiled last
            run.torque(0.0, run.carry.z)
            model.frames(q)
            return
        # no run active: compiles the batched loop without calling the loop (its address 0), which another process
        # may be compiling meanwhile
        ig.advance_batch(0, 2, 0, np.zeros(2, dtype=bool), np.full(2, 1e-3), np.zeros((2, 2)), runs, run.method,
                         run.tol, run.law, np.zeros(2, dtype=np.int64), np.zeros((2, run.carry.z.size)),
                         np.zeros((2, *run.ws.kw.frame.shape)))
    elif part == "loop":
        from .analysis import linearize
        from .inputs.torques import ExpressionTorque
        from .reduction import AIM
        from .simulation.simulate import simulate

        _loop_trials(model)
        law = ExpressionTorque(list(LAW))
        t = np.linspace(0.0, 0.01, 3)
        for m in (model, AIM(1).reduce(model)):
            simulate(m, (0.0, 0.01), law, t_eval=t)
        simulate(model, (0.0, 0.01), law, method="Rodas4")
        linearize(model, [0.0, 0.0])
    else:
        raise ValueError(f"part = {part!r} is not allowed; expected one of {', '.join(PARTS)}")


def _spawn(*parts: str) -> subprocess.Popen:
    """A second process compiling ``parts`` in turn."""
    return subprocess.Popen([sys.executable, "-m", "flexarm.precompile", "--part", *parts])


def precompile() -> float:
    """Compile everything (in two processes where the parts are independent); returns the seconds it took."""
    start = time.perf_counter()
    other = _spawn("complex")
    compile_part("kernel")
    if other.wait() != 0:
        raise RuntimeError("flexarm.precompile: compiling the MPC's condensing or the complex kernel failed")
    # beside the loop: its other callees, then the batched loop and its list of runs (which link no loop)
    lists = _spawn("helpers", "series", "lists", "batch")
    compile_part("loop")
    if lists.wait() != 0:
        raise RuntimeError("flexarm.precompile: compiling the loop's callees, the series or the batched loop failed")
    return time.perf_counter() - start


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "--part":
        for name in sys.argv[2:]:
            compile_part(name)
    else:
        print(f"flexarm: compiled kernels cached in {precompile():.1f} s")
