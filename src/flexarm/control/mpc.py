"""Nonlinear model predictive control (``[controller] type = "mpc"``): real-time iterations on the kernel's own
equations, checked in closed loop on the nonlinear plant.

The prediction model is the scenario's (``[reduction]``, e.g. AIM(1 of 3)) as CasADi expressions of the
kernel's own code, in their ``implicit`` form (:meth:`~flexarm.equations.model.Model.to_casadi`):

- **Transcription:** ``horizon`` intervals of the control period ``dt``, a constant torque on each, one Radau IIA
  collocation interval of degree 3 per period, the same as ``flexarm plan``'s (:mod:`.plan`). An AIM model's
  fast coordinates are unknowns at the collocation points with the manifold residual F = 0 as equations.
- **One SQP step per sample** (real-time iteration, Gauss–Newton): the residuals of all intervals and their
  Jacobians come from one mapped CasADi function, generated as C and compiled when the controller is built,
  evaluated on our own arrays (casadi's ``FunctionBuffer``); each interval's stage unknowns are eliminated from
  its linearized collocation equations (one batched solve), the states are condensed onto the torques, which
  are blocked (:data:`BLOCKS`: the first four intervals free, then longer blocks), and the QP is solved by DAQP
  (casadi ``conic``, :data:`QP_SOLVER`).
- **Cost:** dt Σ (x − x_ref)ᵀ Q (x − x_ref) + (u − u_ref)ᵀ R (u − u_ref), with Q from ``weights`` over named
  outputs or states and R = diag(r), as for the LQR (:func:`~flexarm.control.design.lqr`), and the terminal
  cost of the discrete LQR at the target (its Riccati solution), so that a horizon shorter than the move still
  steers to the target.
- **Constraints:** the torque limits are hard; ``tip_limit`` bounds every flexible link's tip deflection at the
  end of each interval softly, with an exact ℓ∞ penalty: one slack s ≥ 0 per flexible link, |w| ≤ tip_limit + s
  at every interval, at :data:`TIP_PENALTY` per metre (plus 1e-6 of it on s², to keep the QP strictly convex).
- **Warm start:** each sample starts from the previous solution shifted by one interval. A QP the solver
  does not solve counts as a failure, and the previous solution's shifted torque is applied.

The closed loop (:func:`run_mpc`) steps the plant with the compiled integrator of ``flexarm simulate``: the
torque computed at t_k is held from t_k to t_k + dt (the solve's own time is measured, and must stay within dt
for the controller to keep its rate). The controller reads the plant's state, by name on the prediction model's
coordinates, or, given ``measurements``, an extended Kalman filter's estimate from the plant's sensors
(:class:`ExtendedKalman`: predicted by the MPC's own first interval, updated by the sensors' rows at the target;
its time counts with the solve's).
"""

from __future__ import annotations

import gc
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from ..equations import kernel as kn
from .design import ControlError

__all__ = ["RealTimeMPC", "MPCStep", "MPCRun", "ExtendedKalman", "Sensors", "run_mpc", "TIP_PENALTY", "PREPARATION_ITERATIONS", "BLOCKS",
           "QP_SOLVER"]

_LOG = logging.getLogger("flexarm.mpc")
#: weight of the exact penalty on a tip-deflection bound's violation, per metre of violation and per interval
TIP_PENALTY: float = 1e4
#: SQP iterations at the initial state before the loop starts (the first sample then starts converged)
PREPARATION_ITERATIONS: int = 20
#: the QP solver of every iteration (a casadi conic plugin)
QP_SOLVER: str = "daqp"


@dataclass
class MPCStep:
    """One sample: the torque applied, the solve's wall time, whether the QP was solved, and the prediction's first
    interval (the state it predicts at the next sample, and that state's derivatives by the state and torque)."""

    u: np.ndarray
    seconds: float
    ok: bool
    x_next: np.ndarray | None = None
    A: np.ndarray | None = None
    B: np.ndarray | None = None


class RealTimeMPC:
    """Real-time-iteration NMPC on a CasADi model (module notes).

    Parameters
    ----------
    cm : CasadiModel of the prediction model (``model.to_casadi()``).
    Q, R : state (n_x × n_x) and torque (n_u × n_u) weights of the continuous cost.
    x_ref, u_ref : the target state and its holding torque.
    limit : |τ| limits (N m). tip_limit : |w_tip| bound (m) or None. dt : control period (s). horizon : intervals.
    """

    def __init__(self, cm, Q: np.ndarray, R: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray, limit: np.ndarray,
                 tip_limit: float | None, dt: float, horizon: int) -> None:
        import casadi as ca
        from scipy.linalg import solve_discrete_are

        from .plan import COLLOCATION_DEGREE, radau_interval

        self.nx, self.nz, self.nu, self.N, self.dt = len(cm.state_names), cm.n_fast, limit.size, horizon, dt
        nx, nz, nu, N, d = self.nx, self.nz, self.nu, horizon, COLLOCATION_DEGREE
        self.d = d
        self.nt = sum(name.startswith("w_tip_") for name in cm.output_names) if tip_limit is not None else 0
        xk, uk = ca.SX.sym("xk", nx), ca.SX.sym("uk", nu)
        xi, zk = ca.SX.sym("xi", nx, d), ca.SX.sym("zk", nz, d)
        defects, residuals, tipvals = radau_interval(cm, [xk] + [xi[:, j] for j in range(d)], uk, zk, dt)
        g = ca.vertcat(*[r for j in range(d) for r in (defects[j], *residuals[j:j + 1])])  # point by point
        s = ca.vertcat(ca.vec(xi), ca.vec(zk))
        w = ca.vertcat(*tipvals[-1]) if self.nt else ca.SX(0, 1)  # the tips at the interval's end
        self.ns = s.shape[0]
        # outputs transposed, so that each interval's matrices come out C-ordered in our arrays (see _bind)
        outs = [ca.densify(v).T for v in (ca.jacobian(g, s), ca.horzcat(ca.jacobian(g, xk), ca.jacobian(g, uk), g),
                                          w, ca.horzcat(ca.jacobian(w, s), ca.jacobian(w, uk)))]
        t0 = time.perf_counter()
        # one interval after another: casadi's thread map starts its threads at every call, which costs more
        # than the ~0.1 ms the 40 intervals take
        self._intervals = _compiled("mpc_interval", [xk, s, uk], outs).map(N, "serial")
        ns, nt = self.ns, self.nt
        # the evaluation works on our own arrays (casadi's FunctionBuffer: no conversion per call); a (rows, N·cols)
        # output's nonzeros, column-major, are an (N, cols, rows) array
        self._in = [np.zeros((N, nx)), np.zeros((N, ns)), np.zeros((N, nu))]
        self._out = [np.zeros((N, ns, ns)), np.zeros((N, ns, nx + nu + 1)), np.zeros((N, nt)),
                     np.zeros((N, nt, ns + nu))]
        self._eval_intervals = _bind(self._intervals, self._in, self._out)
        self.build_seconds = time.perf_counter() - t0
        _LOG.info("MPC: the interval's linearization compiled in %.3g s", self.build_seconds)
        self.limit, self.tip_limit = np.asarray(limit, float), tip_limit
        self.x_ref, self.u_ref = np.asarray(x_ref, float), np.asarray(u_ref, float)
        self.Q, self.R = Q * dt, R * dt
        self.X = np.tile(self.x_ref, (N + 1, 1))
        self.S = np.tile(self._stage_guess(self.x_ref), (N, 1))
        self.U = np.tile(self.u_ref, (N, 1))
        self._Rd = np.diag(self.R).copy()  # (writable: np.diag gives a read-only view, which numba types apart)
        # move blocking: the torque is one unknown over each block of intervals (BLOCKS, scaled to the horizon)
        sizes = _blocks(N)
        self.blocks = sizes
        nb = nu * len(sizes)
        self._nb = nb
        self._blk = np.repeat(np.arange(len(sizes)), sizes).astype(np.int64)  # the block of each interval
        self._starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])  # each block's first interval
        self._blocking = np.kron(np.eye(len(sizes))[self._blk], np.eye(nu))  # (N·nu, nb): v -> each interval's u
        nt_ = self.nt
        self._sol = np.zeros((N, ns, nx + nu + 1))
        self._G, self._e = np.zeros((N + 1, nx, nb)), np.zeros((N + 1, nx))
        self._H, self._g = np.zeros((nb, nb)), np.zeros(nb)
        self._Aw, self._w0 = np.zeros((N * nt_, nb)), np.zeros(N * nt_)
        # the terminal cost: the discrete LQR at the target, on this transcription's own linearization there
        self._Qs = np.zeros((N + 1, nx, nx))
        self._condense()
        r0 = nx * (d - 1)
        A0, B0 = self._sol[0, r0:r0 + nx, :nx], self._sol[0, r0:r0 + nx, nx:nx + nu]
        self.P = solve_discrete_are(A0, B0, self.Q, self.R)
        self._Qs[1:N] = self.Q
        self._Qs[N] = self.P
        nv, na = nb + self.nt, max(2 * self.nt * N, 1)
        qp = ca.conic("mpc_qp", QP_SOLVER, {"h": ca.DM.ones(nv, nv).sparsity(), "a": ca.DM.ones(na, nv).sparsity()},
                      {"error_on_fail": False})
        self._qp = qp
        self._qin = {qp.name_in(i): np.zeros(qp.nnz_in(i)) for i in range(qp.n_in())}
        self._qin["h"], self._qin["a"] = np.zeros((nv, nv)), np.zeros((na, nv), order="F")
        qin = self._qin
        if self.nt:  # the slacks (their columns, cost and bounds) and the rows' open sides are fixed
            nt = self.nt
            A = qin["a"]
            for t in range(nt):
                A[np.arange(t, N * nt, nt), nb + t] = -1.0
                A[N * nt + np.arange(t, N * nt, nt), nb + t] = 1.0
            qin["lba"][: N * nt], qin["uba"][N * nt:] = -np.inf, np.inf
            qin["h"][nb:, nb:] = np.eye(nt) * (2e-6 * TIP_PENALTY)
            qin["g"][nb:] = TIP_PENALTY
            qin["lbx"][nb:], qin["ubx"][nb:] = 0.0, np.inf
        else:
            qin["lba"][:], qin["uba"][:] = -np.inf, np.inf
        self._qout = {"x": np.zeros(nv), "cost": np.zeros(1)}
        self._solve_qp = _bind(qp, [self._qin[qp.name_in(i)] for i in range(qp.n_in())],
                               [self._qout.get(qp.name_out(i)) for i in range(qp.n_out())])
        self.failures = 0
        self.iterations = 0

    def _stage_guess(self, x: np.ndarray) -> np.ndarray:
        """Stage unknowns (x at the d collocation points, then r there) of an interval held at x."""
        return np.concatenate([np.tile(x, self.d), np.zeros(self.nz * self.d)])

    def _evaluate(self) -> None:
        """The intervals' residuals and Jacobians at the current guess, into ``self._out``."""
        self._in[0][:] = self.X[:-1]
        self._in[1][:] = self.S
        self._in[2][:] = self.U
        self._eval_intervals()
        if self._eval_intervals.buffer.ret() != 0:
            raise ControlError(f"MPC: evaluating the prediction model's intervals failed (casadi status "
                               f"{self._eval_intervals.buffer.ret()})")

    def _condense(self) -> None:
        """The linearized, condensed problem at the current guess (:func:`condense`) into the work arrays."""
        self._evaluate()
        r0 = self.nx * (self.d - 1)
        bad = condense(*self._out, self.S[:, r0:r0 + self.nx] - self.X[1:], self._Qs, self.X - self.x_ref, self._Rd,
                       self.U - self.u_ref, self._blk, r0, self._sol, self._G, self._e, self._H, self._g, self._Aw,
                       self._w0)
        if bad > 0:
            raise ControlError(f"MPC: the collocation equations of interval {bad - 1} are singular at the current "
                               "guess (its stage unknowns cannot be eliminated)")
        if bad < 0:
            raise ControlError(f"MPC: the collocation equations of interval {-bad - 1} are not finite at the current "
                               "guess (the prediction model's residuals or Jacobians hold NaN or inf)")

    def iterate(self, x0: np.ndarray) -> bool:
        """One SQP (Gauss–Newton) step of the problem from ``x0``; the guess moves to its solution."""
        N, nx, nu, nt = self.N, self.nx, self.nu, self.nt
        self.X[0] = x0
        self._condense()
        sol, G, e, Aw, w0 = self._sol, self._G, self._e, self._Aw, self._w0
        qin = self._qin
        nb = self._nb
        qin["h"][:nb, :nb] = self._H
        qin["g"][:nb] = self._g
        # every interval of a block within the limits (the blocks are runs of consecutive intervals)
        qin["lbx"][:nb] = np.maximum.reduceat(-self.limit - self.U, self._starts, axis=0).reshape(-1)
        qin["ubx"][:nb] = np.minimum.reduceat(self.limit - self.U, self._starts, axis=0).reshape(-1)
        if nt:  # |w_k| <= tip_limit + s at the end of every interval (one slack s per flexible link)
            A = qin["a"]
            A[: N * nt, :nb], A[N * nt:, :nb] = Aw, Aw
            qin["uba"][: N * nt], qin["lba"][N * nt:] = self.tip_limit - w0, -self.tip_limit - w0
        self._solve_qp()
        stats = self._solve_qp.buffer.stats()
        ok = bool(stats.get("success", False))
        self.iterations += 1
        if not ok:
            self.failures += 1
            return False
        v = self._qout["x"][:nb]
        dU = (self._blocking @ v).reshape(N, nu)
        dX = G @ v + e
        self.U = self.U + dU
        ds = (sol[:, :, :nx] @ dX[:-1, :, None])[:, :, 0] + (sol[:, :, nx:nx + nu] @ dU[:, :, None])[:, :, 0] + sol[:, :, -1]
        self.S = self.S + ds
        self.X = self.X + dX
        self.X[1:] = self.S[:, nx * (self.d - 1): nx * self.d]  # the states are the intervals' ends
        return True

    def shift(self) -> None:
        """Move the guess one interval on (the last interval repeated)."""
        self.X = np.vstack([self.X[1:], self.X[-1:]])
        self.S = np.vstack([self.S[1:], self.S[-1:]])
        self.U = np.vstack([self.U[1:], self.U[-1:]])

    def step(self, x0: np.ndarray) -> MPCStep:
        """The torque for the measured state ``x0``: one real-time iteration, then the guess is shifted."""
        t0 = time.perf_counter()
        ok = self.iterate(x0)
        u = np.clip(self.U[0], -self.limit, self.limit).copy()  # after a failure: the shifted previous torque
        r0, nx = self.nx * (self.d - 1), self.nx
        x_next = self.X[1].copy()
        A, B = self._sol[0, r0:r0 + nx, :nx].copy(), self._sol[0, r0:r0 + nx, nx:nx + self.nu].copy()
        self.shift()
        return MPCStep(u, time.perf_counter() - t0, ok, x_next, A, B)


class ExtendedKalman:
    """An extended Kalman filter on the prediction model, for an MPC that reads sensors.

    The prediction is the MPC's own first interval: x̂⁻ = the state it predicts for the next sample, P⁻ = A P Aᵀ +
    B (``process`` I) Bᵀ (process noise entering with the torques, as for the LQG's observer). The measurements are
    linear in the state at the target, y ≈ y_ref + C (x − x_ref) + D (u − u_ref), rows of the linear model's
    outputs; R = diag(``noise``). It starts at the plant's known initial state, P = 0.
    """

    def __init__(self, C: np.ndarray, D: np.ndarray, y_ref: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
                 noise: np.ndarray, process: float, x0: np.ndarray) -> None:
        self.C, self.D, self.y_ref, self.x_ref, self.u_ref = C, D, y_ref, x_ref, u_ref
        self.R, self.process = np.diag(noise), float(process)
        self.x, self.P = np.array(x0, dtype=float), np.zeros((x0.size, x0.size))

    def update(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The estimate after the measurement ``y`` taken with the torque ``u`` held."""
        C = self.C
        S = C @ self.P @ C.T + self.R
        K = np.linalg.solve(S, C @ self.P).T
        innovation = y - (self.y_ref + C @ (self.x - self.x_ref) + self.D @ (u - self.u_ref))
        self.x = self.x + K @ innovation
        self.P = (np.eye(self.x.size) - K @ C) @ self.P
        return self.x

    def predict(self, st: MPCStep) -> None:
        """Move to the next sample with the MPC's prediction of it."""
        self.x = st.x_next
        self.P = st.A @ self.P @ st.A.T + self.process * st.B @ st.B.T


#: move blocking over a horizon of 40 intervals: the first four torques free, then longer blocks
BLOCKS: tuple[int, ...] = (1, 1, 1, 1, 2, 2, 4, 4, 8, 16)


def _blocks(N: int) -> list[int]:
    """Block lengths summing to N: :data:`BLOCKS` scaled to the horizon (at least one interval each)."""
    scale = N / sum(BLOCKS)
    sizes = [max(1, round(b * scale)) for b in BLOCKS]
    while sum(sizes) > N:
        sizes[sizes.index(max(sizes))] -= 1
    sizes[-1] += N - sum(sizes)
    return [b for b in sizes if b > 0]


@njit(cache=True, _nrt=False)
def _matmul(A, B, out):  # pragma: no cover
    """out = A B (2-D arrays), written as loops."""
    for i in range(A.shape[0]):
        for c in range(B.shape[1]):
            acc = 0.0
            for j in range(A.shape[1]):
                acc += A[i, j] * B[j, c]
            out[i, c] = acc


@njit(cache=True)
def condense(Js, rhs, w, Wsu, gap, Qs, dev, Rd, du0, blk, r0, sol, G, e, H, gvec, Aw, w0):  # pragma: no cover
    """The linearized problem of one real-time iteration, condensed onto the blocked torques (compiled).

    Per interval k: ds = sol_k·(dx_k, du_k, 1) with sol_k = −J_s⁻¹ [J_x, J_u, g] (the stage unknowns eliminated);
    the interval's end, rows ``r0:r0+nx`` of s, is x_{k+1} = A dx_k + B du_k + c (``gap``: the guess's own
    mismatch); the tip w = w0 + Wx dx_k + Wu du_k. Then dX_k = G_k v + e_k over the blocked torques v (``blk[k]``:
    interval k's block), and the QP's H = Σ G_kᵀ Q_k G_k + blocked R, g = Σ G_kᵀ Q_k (X̄_k − x_ref + e_k) +
    blocked R (Ū − u_ref), the tip rows Aw v + w0. Every output array is filled in place. Returns 0, k + 1 when
    interval k's J_s is singular, or −(k + 1) when its J_s or right-hand side is not finite.

    The products are written as loops and J_s is factored by the kernel's LU (:func:`~flexarm.equations.kernel.lu_factor`):
    the matrices are small, and numba's typing of ``np.linalg.solve`` and ``@`` for these operands took most of
    the function's compile time.
    """
    N, ns, m = rhs.shape
    nx, nb = G.shape[1], G.shape[2]
    nu = Rd.size
    nt = w.shape[1]
    LU = np.empty((ns, ns))
    piv = np.empty(ns, dtype=np.int64)
    col = np.empty(ns)
    A = np.empty((nx, nx))
    WsSol = np.empty((nt, m))
    QG = np.empty((nx, nb))
    xk = np.empty(nx)
    G[0] = 0.0
    e[0] = 0.0
    H[:, :] = 0.0
    gvec[:] = 0.0
    for k in range(N):
        for i in range(ns):
            for j in range(ns):
                if not np.isfinite(Js[k, i, j]):
                    return -(k + 1)
                LU[i, j] = Js[k, i, j]
            for c in range(m):
                if not np.isfinite(rhs[k, i, c]):
                    return -(k + 1)
        if not kn.lu_factor(LU, piv):
            return k + 1
        for c in range(m):
            for i in range(ns):
                col[i] = rhs[k, i, c]
            kn.lu_solve(LU, piv, col)
            for i in range(ns):
                sol[k, i, c] = -col[i]
        for i in range(nx):
            for j in range(nx):
                A[i, j] = sol[k, r0 + i, j]
        c0 = blk[k] * nu
        _matmul(A, G[k], G[k + 1])
        for i in range(nx):
            for j in range(nu):
                G[k + 1, i, c0 + j] += sol[k, r0 + i, nx + j]
            acc = sol[k, r0 + i, m - 1] + gap[k, i]
            for j in range(nx):
                acc += A[i, j] * e[k, j]
            e[k + 1, i] = acc
        if nt > 0:
            _matmul(Wsu[k, :, :ns], sol[k], WsSol)
            for t in range(nt):
                row = k * nt + t
                for c in range(nb):
                    acc = 0.0
                    for i in range(nx):
                        acc += WsSol[t, i] * G[k, i, c]
                    Aw[row, c] = acc
                for j in range(nu):
                    Aw[row, c0 + j] += Wsu[k, t, ns + j] + WsSol[t, nx + j]
                acc = w[k, t] + WsSol[t, m - 1]
                for i in range(nx):
                    acc += WsSol[t, i] * e[k, i]
                w0[row] = acc
        for j in range(nu):
            H[c0 + j, c0 + j] += Rd[j]
            gvec[c0 + j] += Rd[j] * du0[k, j]
    for k in range(N + 1):  # H += G_kᵀ Q_k G_k, g += (Q_k G_k)ᵀ (dev_k + e_k)
        _matmul(Qs[k], G[k], QG)
        for i in range(nx):
            xk[i] = dev[k, i] + e[k, i]
        for a in range(nb):
            for b in range(nb):
                acc = 0.0
                for i in range(nx):
                    acc += G[k, i, a] * QG[i, b]
                H[a, b] += acc
            acc = 0.0
            for i in range(nx):
                acc += QG[i, a] * xk[i]
            gvec[a] += acc
    return 0


def _bind(fn, inputs: list, outputs: list):
    """``fn`` evaluated on our own arrays (their memory, C-ordered, is the nonzeros of each argument in
    column-major order); returns the call."""
    fb, evaluate = fn.buffer()
    for i, a in enumerate(inputs):
        fb.set_arg(i, memoryview(a.reshape(-1, order="A")))
    for i, a in enumerate(outputs):
        if a is not None:
            fb.set_res(i, memoryview(a.reshape(-1, order="A")))

    def call() -> None:
        evaluate()

    call.buffer = fb  # the buffer holds the arrays' memory: keep it with the call
    call.arrays = (inputs, outputs)
    return call


def _compiled(name: str, inputs, outputs):
    """The CasADi function, generated as C and compiled by the C compiler, or run in CasADi's virtual machine when
    there is none (the same values, slower).

    The C file and library go to a folder of the system's temporary directory, removed once the library is loaded
    (the user's directory gets no files, and one that takes none does not cost the compiled code). The compiler
    runs as a subprocess of Python's: a Ctrl-C while it runs stops the command (CasADi's own shell compiler runs it
    through ``system``, which ignores the signal in the caller, and the run went on)."""
    import os
    import shutil
    import subprocess
    import tempfile

    import casadi as ca

    f = ca.Function(name, inputs, outputs)
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:  # pragma: no cover - no compiler
        _LOG.info("MPC: no C compiler: the linearization runs in CasADi's virtual machine")
        return f
    folder = tempfile.mkdtemp(prefix="flexarm-casadi-")
    try:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(f)
        source = gen.generate(folder + os.sep)
        library = os.path.join(folder, f"{name}.so")
        done = subprocess.run([cc, "-O2", "-fPIC", "-shared", source, "-o", library], capture_output=True,
                              text=True)
        if done.returncode != 0:  # pragma: no cover - a compiler that fails
            _LOG.info("MPC: compiling the linearization failed (%s); it runs in CasADi's virtual machine",
                      " ".join(done.stderr.split())[:200])
            return f
        return ca.external(name, library)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@dataclass
class MPCRun:
    """What :func:`run_mpc` gives: the plant's run under the controller and the solve statistics."""

    result: Any  # SimulationResult of the plant (the result contract of flexarm simulate)
    t: np.ndarray  # sample times (s)
    u: np.ndarray  # (n_samples, n_joints) torques held from each sample (N m)
    seconds: np.ndarray  # the solve's wall time at each sample (s)
    ok: np.ndarray  # whether each QP was solved

    def summary(self, dt: float) -> dict[str, Any]:
        """``solve_ms`` (median, p95, max), iterations, failures, and the solves that overran the period."""
        ms = 1e3 * self.seconds
        return {"solve_ms": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                             "max": float(np.max(ms))},
                "iterations": int(self.ok.size), "failures": int(np.sum(~self.ok)),
                "over_period": int(np.sum(self.seconds > dt))}


@dataclass
class Sensors:
    """What an MPC with an observer reads: the measurement rows G on the plant's state, the encoders'
    quantization steps (rad, 0 for other sensors), and the filter."""

    G: np.ndarray
    steps: np.ndarray | None
    ekf: ExtendedKalman


def run_mpc(plant, mpc: RealTimeMPC, y0: np.ndarray, t_span: tuple[float, float], select: np.ndarray,
            t_eval: np.ndarray, *, outputs=None, rtol: float = 1e-8, atol: float = 1e-10,
            progress=None, observer: Sensors | None = None) -> MPCRun:
    """The closed loop of ``mpc`` on ``plant`` from ``y0``: at every sample the plant's state, read on the prediction
    model's coordinates (``select``: their rows of the plant's state), or with ``observer`` the filter's estimate
    from the plant's sensors (encoders rounded to their counts), gives the torque held over the period by the
    compiled integrator, which writes the outputs at ``t_eval`` on its way (module notes)."""
    from ..equations import dynamics as dy
    from ..inputs import laws
    from ..inputs.torques import HeldTorque
    from ..schema import SMALL_DEFLECTION_LIMIT
    from ..simulation import integrators as ig
    from ..simulation.monitor import StopSignals
    from ..simulation.result import FAILED, INTERRUPTED, SUCCESS, build_result
    from ..simulation.simulate import stiff_method, switch_ratio

    t0, t1 = t_span
    nj, ns = plant.n_joints, plant.n_state
    law = laws.compile_law(HeldTorque(nj), nj)
    z0 = np.concatenate([np.asarray(y0, float), [0.0, 0.0]])  # the loop's state carries ∫τ·θ̇ and the dissipation
    te = np.asarray(t_eval, dtype=float)
    # the plant steps as flexarm simulate's default does: "auto", explicit until the arm is stiff
    run = ig.CompiledRun(plant.form, dy.scratch(plant.form), law, "auto", z0, t0, rtol=rtol, atol=atol, t_eval=te,
                         ratio=switch_ratio(plant, rtol), stiff=stiff_method(plant))
    dt = mpc.dt
    n = int(np.ceil((t1 - t0) / dt - 1e-9))
    x = run.carry.z[:ns][select]
    start = time.perf_counter()
    for _ in range(PREPARATION_ITERATIONS):
        mpc.iterate(x)
    mpc.failures = mpc.iterations = 0
    T, U, S, OK = t0 + np.arange(n) * dt, np.zeros((n, nj)), np.zeros(n), np.zeros(n, bool)
    collecting = gc.isenabled()
    gc.collect()
    gc.disable()  # a real-time loop: no collector pause inside a sample (the loop allocates only small arrays)
    try:
        with StopSignals() as stops:  # Ctrl-C or SIGTERM: the loop stops at the next sample, keeping its run
            status, message, reached = _loop(run, mpc, plant, select, te, t0, t1, dt, n, T, U, S, OK, z0, progress,
                                             observer, stops)
    finally:
        if collecting:
            gc.enable()
    if status == STOPPED:  # the samples solved before the stop
        k = int(round((reached - t0) / dt))
        T, U, S, OK = T[:k], U[:k], S[:k], OK[:k]
    elif status < 0 or status == 2:
        k = int(np.searchsorted(T, reached, side="right"))
        T, U, S, OK = T[:k], U[:k], S[:k], OK[:k]
    wall = time.perf_counter() - start
    buf = run.buf
    m = run.k_out
    Y = buf.Y[:m].T
    st = run.stats()
    res = build_result(plant, outputs, buf.TT[:m].copy(), Y[:ns], buf.Tau[:, :m].copy(), Y[ns], Y[ns + 1],
                       status=SUCCESS if status == 0 else INTERRUPTED if status == STOPPED else FAILED,
                       message=message, nfev=int(st["nfev"]),
                       njev=int(st["njev"]), nlu=int(st["nlu"]), wall=wall,
                       method=("DOP853-compiled" if run.method.explicit else "RK45-compiled")
                       + (f" + {stiff_method(plant)}" if st["switches"] > 0 else ""),
                       attrs={"rtol": rtol, "atol": atol, "t_span": (t0, t1), "controller": "mpc",
                              "steps": int(st["steps"]),
                              # (also a signal in the last sample, which found the loop at its end)
                              **({"stop_signal": stops.stop_signal} if stops.stop_signal is not None else {})},
                       deflection_limit=SMALL_DEFLECTION_LIMIT)
    return MPCRun(res, T, U, S, OK)


#: the status of :func:`_loop` stopped by a signal (``stops``) at a sample.
STOPPED = 3


def _loop(run, mpc, plant, select, te, t0, t1, dt, n, T, U, S, OK, z0, progress, observer, stops=None):
    """The samples of :func:`run_mpc`: solve, hold, integrate to the next sample; (status, message, t reached).
    Once ``stops`` (a StopSignals) has caught a signal, the loop ends at the next sample (status STOPPED)."""
    from ..simulation import integrators as ig

    ns = plant.n_state
    k_out = int(np.searchsorted(te, t0, side="right"))  # outputs at t0 (and before): the initial state
    buf = run.buf
    status, message, reached = 0, "The solver successfully reached the end of the integration interval.", t0
    u_held = run.buf.hold.copy()
    for k in range(n):
        if k > 0 and stops is not None and stops.stopped:  # (after the first sample, which writes the first rows)
            return STOPPED, f"interrupted at t = {reached:.6g} s ({stops.stop_signal})", reached
        if observer is None:
            st = mpc.step(run.carry.z[:ns][select])
            seconds = st.seconds
        else:  # the estimate from the sensors, its time counted with the solve's
            started = time.perf_counter()
            y = observer.G @ run.carry.z[:ns]
            if observer.steps is not None:
                q = observer.steps > 0
                y[q] = np.round(y[q] / observer.steps[q]) * observer.steps[q]
            st = mpc.step(observer.ekf.update(y, u_held))
            observer.ekf.predict(st)
            seconds = time.perf_counter() - started
        u_held = st.u
        U[k], S[k], OK[k] = st.u, seconds, st.ok
        buf.hold[:] = st.u
        if k == 0:
            for i in range(k_out):
                buf.TT[i], buf.Y[i], buf.Tau[:, i] = te[i], z0, st.u
            run.carry.s[ig.S_KOUT] = k_out
        run.restart()
        status = run.advance(min(t0 + (k + 1) * dt, t1), 100_000_000)
        reached = float(run.carry.s[ig.S_T])
        if status < 0 or status == 2:
            message = (f"the plant's integration failed at t = {reached:.6g} s under MPC: "
                       f"{ig.status_text(status)}")
            break
        if progress is not None:
            progress(k + 1, n)
        if (k + 1) % max(1, n // 10) == 0 or k + 1 == n:
            _LOG.info("MPC: t = %.3g of %.3g s, solves %.3g ms median so far, %d failed", reached, t1,
                      1e3 * float(np.median(S[: k + 1])), int(np.sum(~OK[: k + 1])))
    return status, message, reached
