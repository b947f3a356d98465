"""Compile flexarm's numba kernels into the on-disk cache: ``python -m flexarm.precompile``.

Run once after installing (``make install`` does): it runs a tiny arm through every compiled function —
the kernel for real and complex states, the model's evaluation (AIM manifold included), the geometry
and energy series, the torque laws, and the one integration loop (explicit pairs, Rodas4, the switch of
``auto``) and the loop over many runs of the batched environment — so that no later run compiles. The real
and the complex kernels are independent, so they compile in two processes at once (beside the complex one,
the shorter part, the torque laws and the MPC's condensing, which call no kernel, and the real kernel's
series, which the real part has cached by then). The loop, which calls both, is compiled next; a second
process compiles beside it the loop's callees that it meets last (:func:`_loop_helpers`), then what calls no
loop: the batched loop's typed list of runs, the torque of a run, the real frames, and the batched loop itself,
which calls the loop through its address rather than linking it. Loading the cache afterwards takes well under a
second.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

PARTS = ("complex", "real", "loop", "helpers", "lists", "batch")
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


def _laws_and_condensing() -> None:
    """The torque laws' programs and the MPC's condensing, which call no kernel."""
    from .control.mpc import condense
    from .inputs import laws
    from .inputs.torques import ExpressionTorque

    law = laws.compile_law(ExpressionTorque(list(LAW)), 2)
    stack, out = np.zeros(laws.stack_size(law)), np.zeros(2)
    laws.torque(0.0, np.zeros(2), np.zeros(2), law, stack, out)
    laws.torque_rate(0.0, np.zeros(2), np.zeros(2), law, stack, out)
    N, ns, nx, nu, nt, nb = 2, 3, 1, 1, 1, 2  # the condensing's array shapes: N, ns, nx, nu, nt, blocks
    condense(np.tile(np.eye(ns), (N, 1, 1)), np.ones((N, ns, nx + nu + 1)), np.zeros((N, nt)),
             np.zeros((N, nt, ns + nu)), np.zeros((N, nx)), np.ones((N + 1, nx, nx)), np.zeros((N + 1, nx)),
             np.ones(nu), np.zeros((N, nu)), np.arange(N, dtype=np.int64), 0, np.zeros((N, ns, nx + nu + 1)),
             np.zeros((N + 1, nx, nb)), np.zeros((N + 1, nx)), np.zeros((nb, nb)), np.zeros(nb),
             np.zeros((N * nt, nb)), np.zeros(N * nt))


def _loop_helpers(model) -> None:
    """The loop's larger callees that it meets last (the system Jacobian with its finite differences and ∂ż/∂t,
    the divergence location, the end of an accepted step), compiled for the types the loop passes them, so that
    the loop, compiled meanwhile in another process, finds them in the cache instead of compiling them itself."""
    from numba import typeof, types

    from .equations import dynamics as dy
    from .inputs import laws
    from .inputs.torques import ExpressionTorque
    from .simulation import integrators as ig

    law = laws.compile_law(ExpressionTorque(list(LAW)), 2)
    run = ig.CompiledRun(model.form, dy.scratch(model.form), law, "auto", np.zeros(model.n_state + 2), 0.0,
                         rtol=1e-6, atol=1e-9, t_eval=np.zeros(3), ratio=1.0)
    F, B = types.float64, types.boolean
    z, s = typeof(run.carry.z), typeof(run.carry.s)
    form, law_t, buf, ws = (typeof(v) for v in (run.form, run.law, run.buf, run.ws))
    row = typeof(run.buf.tmp[0])
    ig._system_jacobian.compile((F, z, form, law_t, buf, ws, B))
    ig._locate_divergence.compile((F, F, z, z, row, row, F, F, form, law_t, buf, ws, s))
    dy.end_step.compile((form, ws, F, B))


def compile_part(part: str) -> None:
    """Compile one part: "complex" (complex-step kernel, Jacobian, geometry; the laws and the MPC's
    condensing; the real kernel's series), "real" (the kernel and the model's evaluation), "loop" (the
    integration loop and what calls it), "helpers" (:func:`_loop_helpers`), "lists" (the typed list of runs of
    the batched loop, a run's torque, the real frames) or "batch" (the loop over many runs,
    :func:`~flexarm.simulation.integrators.advance_batch`, and the lists)."""
    model = _model()
    nq = model.n_q
    q = np.zeros(nq)
    if part == "complex":
        from .equations import kernel as kn

        kn.forces_c(q.astype(complex), q.astype(complex), model.form.kd, kn.work(model.form.kd, np.complex128))
        model.state_jacobian(np.zeros(2 * nq), np.zeros(model.n_joints))
        model.frames(q.astype(complex))
        _laws_and_condensing()  # (independent of the kernel: here, where they balance the real kernel's part)
        # the real kernel's series, last: the real part has cached its kernel by then (else this compiles it too)
        model.energies(np.zeros((1, nq)), np.zeros((1, nq)))
        model.points(q, [(2, 0.1)])
        model.deflection(q, 2, [0.1])
    elif part == "real":
        from .reduction import AIM

        aim = AIM(1).reduce(model)
        for m in (model, aim):
            m.rhs(0.0, np.zeros(m.n_state), np.zeros(m.n_joints))
            m.divergence_margin(np.zeros(m.n_state))
            m.coordinates(np.zeros(m.n_state))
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
    compile_part("real")
    if other.wait() != 0:
        raise RuntimeError("flexarm.precompile: compiling the complex kernel failed")
    # beside the loop: the callees it meets last, then the batched loop and its list of runs (which link no loop)
    lists = _spawn("helpers", "lists", "batch")
    compile_part("loop")
    if lists.wait() != 0:
        raise RuntimeError("flexarm.precompile: compiling the loop's callees or the batched loop failed")
    return time.perf_counter() - start


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "--part":
        for name in sys.argv[2:]:
            compile_part(name)
    else:
        print(f"flexarm: compiled kernels cached in {precompile():.1f} s")
