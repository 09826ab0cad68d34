"""Persistent QP solvers for a QP whose structure never changes: set up once, updated in place.

The whole-body QP is solved every 2 ms with the same rows and columns; only the values change.
Through ``qpsolvers`` each solve built scipy sparse matrices and a fresh OSQP workspace (setup,
KKT factorization): about 80 % of a control call, against 14 % for the iterations themselves
(cProfile, ``python -m controllers.mpc.bench``). These solvers keep one workspace, update its
values and warm-start from the previous primal and dual solution.

Problem form (all rows two-sided, an equality has l = u, an unused row infinite bounds):

    minimize 1/2 x^T P x + q^T x   subject to   l <= C x <= u

``P`` (n, n) symmetric and ``C`` (m, n) are passed dense; OSQP keeps the entries of fixed
structural patterns (``pattern``: (m, n) bool, every entry of C that can ever be non-zero;
``P_pattern`` likewise for P, widened and set up anew if a P ever has an entry outside it).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
import scipy.sparse as sp


class QpResult(NamedTuple):
    x: np.ndarray | None  # (n,) or None when not solved
    found: bool
    status: str


class InPlaceSolver(Protocol):
    """A copy (``copy.deepcopy``, e.g. a push sweep's snapshot) sets up its own workspace at its
    first solve, warm-started from the last primal and dual solution, so every copy of one
    state solves alike."""

    def solve(self, P: np.ndarray, q: np.ndarray, C: np.ndarray, l: np.ndarray, u: np.ndarray) -> QpResult: ...

    def reset(self) -> None:
        """Forget the workspace and the warm start (after a failed solve, at an episode's start)."""


def _csc_of_pattern(values: np.ndarray, pattern: np.ndarray) -> sp.csc_matrix:
    """CSC matrix with exactly the entries of ``pattern`` stored (explicit zeros kept)."""
    cols, rows = np.nonzero(pattern.T)  # column-major: by column, rows ascending
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=pattern.shape[1]))])
    return sp.csc_matrix((values.T[pattern.T], rows, indptr), shape=pattern.shape)


class OsqpFixedSparse:
    """OSQP on matrices of one fixed sparsity: the structure is given once (P upper triangular
    and A, CSC), each solve passes their ``.data`` in that order.

    Settings as the ``qpsolvers`` path: ``eps_abs = eps_rel = eps``, polishing on. A solve
    counts as found only at status "solved" (not "solved inaccurate"), as in ``qpsolvers``."""

    def __init__(self, P_upper: sp.csc_matrix, A: sp.csc_matrix, eps: float, polish: bool = True, max_iter: int = 4000):
        import osqp

        self._osqp = osqp
        self.P_upper, self.A = sp.csc_matrix(P_upper, copy=True), sp.csc_matrix(A, copy=True)
        self.eps, self.polish, self.max_iter = eps, polish, max_iter
        self._inf = osqp.constant("OSQP_INFTY")
        self._solver = None
        self._warm: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        self._solver, self._warm = None, None

    def __deepcopy__(self, memo):
        other = OsqpFixedSparse(self.P_upper, self.A, self.eps, self.polish, self.max_iter)
        other._warm = None if self._warm is None else (self._warm[0].copy(), self._warm[1].copy())
        return other

    def solve(self, P_data: np.ndarray, q: np.ndarray, A_data: np.ndarray, l: np.ndarray, u: np.ndarray) -> QpResult:
        osqp = self._osqp
        l, u = np.maximum(l, -self._inf), np.minimum(u, self._inf)
        if self._solver is None:
            self.P_upper.data[:], self.A.data[:] = P_data, A_data
            self._solver = osqp.OSQP()
            self._solver.setup(self.P_upper, q, self.A, l, u, eps_abs=self.eps, eps_rel=self.eps, polishing=self.polish,
                               verbose=False, max_iter=self.max_iter)
            if self._warm is not None:
                self._solver.warm_start(x=self._warm[0], y=self._warm[1])
        else:
            self._solver.update(q=q, l=l, u=u, Px=P_data, Ax=A_data)
        res = self._solver.solve(raise_error=False)
        found = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        if not found:
            return QpResult(None, False, res.info.status)
        self._warm = (np.array(res.x), np.array(res.y))
        return QpResult(self._warm[0].copy(), True, res.info.status)


class OsqpInPlace:
    """``OsqpFixedSparse`` for dense P and C: their entries inside the structural patterns."""

    def __init__(self, pattern: np.ndarray, eps: float, P_pattern: np.ndarray | None = None, polish: bool = True,
                 max_iter: int = 4000):
        self.pattern = np.asarray(pattern, bool)
        self.eps, self.polish, self.max_iter = eps, polish, max_iter
        n = self.pattern.shape[1]
        self._P_pattern = np.triu(np.ones((n, n), bool) if P_pattern is None else np.asarray(P_pattern, bool))
        self._sparse: OsqpFixedSparse | None = None

    def reset(self) -> None:
        self._sparse = None

    def solve(self, P, q, C, l, u) -> QpResult:
        outside = (np.triu(P) != 0) & ~self._P_pattern
        if outside.any():
            self._P_pattern |= outside
            self._sparse = None
        if self._sparse is None:
            self._sparse = OsqpFixedSparse(_csc_of_pattern(P, self._P_pattern), _csc_of_pattern(C, self.pattern),
                                           self.eps, self.polish, self.max_iter)
        return self._sparse.solve(P.T[self._P_pattern.T], q, C.T[self.pattern.T], l, u)


class ProxqpInPlace:
    """ProxQP's dense backend with one workspace, warm-started from the previous result.

    ``eq_rows``: the rows that are equalities or free (l = u, or both infinite); they go to
    ProxQP's equality block (a free row as 0 = 0), the rest to its inequalities. With every row
    as an inequality (l = u for the equalities), 2 % of the walking QPs were reported primal
    infeasible. Settings as the ``qpsolvers`` path: ``eps_abs = eps`` (``eps_rel`` 0), except
    ``max_iter``: ProxQP's default of 10000 let one QP of a robot already falling (a push sweep's
    trial) run for minutes; walking QPs take at most 20 iterations (3 on average)."""

    def __init__(self, n: int, m: int, eps: float, eq_rows: np.ndarray | None = None, max_iter: int = 1000):
        import proxsuite

        self._proxqp = proxsuite.proxqp
        self.n, self.m, self.eps, self.max_iter = n, m, eps, max_iter
        self.eq_rows = np.zeros(0, int) if eq_rows is None else np.asarray(eq_rows, int)
        self.in_rows = np.setdiff1d(np.arange(m), self.eq_rows)
        self._qp = None
        self._warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # x, y, z

    def reset(self) -> None:
        self._qp, self._warm = None, None

    def __deepcopy__(self, memo):
        other = ProxqpInPlace(self.n, self.m, self.eps, self.eq_rows, self.max_iter)
        other._warm = None if self._warm is None else tuple(w.copy() for w in self._warm)
        return other

    def solve(self, P, q, C, l, u) -> QpResult:
        proxqp = self._proxqp
        eq, ineq = self.eq_rows, self.in_rows
        A, b = C[eq], l[eq].copy()
        free = ~np.isfinite(b)
        A[free], b[free] = 0.0, 0.0
        C_in, l_in, u_in = np.ascontiguousarray(C[ineq]), l[ineq], u[ineq]
        P = np.ascontiguousarray(P)
        warm = self._qp is not None
        if warm:
            self._qp.update(H=P, g=q, A=A, b=b, C=C_in, l=l_in, u=u_in)
            self._qp.solve()
        if not warm or self._qp.results.info.status != proxqp.QPSolverOutput.PROXQP_SOLVED:
            # warm-started from the previous result, ProxQP reported 1 % of the walking QPs
            # primal infeasible that it solves from a cold start
            self._cold_solve(P, q, A, b, C_in, l_in, u_in, self._warm if not warm else None)
        status = self._qp.results.info.status
        if status != proxqp.QPSolverOutput.PROXQP_SOLVED:
            return QpResult(None, False, str(status))
        r = self._qp.results
        self._warm = (r.x.copy(), r.y.copy(), r.z.copy())
        return QpResult(r.x.copy(), True, str(status))

    def _cold_solve(self, P, q, A, b, C, l, u, warm: tuple | None) -> None:
        proxqp = self._proxqp
        self._qp = proxqp.dense.QP(self.n, len(self.eq_rows), len(self.in_rows))
        self._qp.settings.eps_abs = self.eps
        self._qp.settings.eps_rel = 0.0
        self._qp.settings.max_iter = self.max_iter
        self._qp.settings.verbose = False
        self._qp.init(P, q, A, b, C, l, u)
        if warm is None:
            self._qp.solve()
        else:  # a copy's first solve: from the original's last solution
            self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
            self._qp.solve(*warm)
        # set only after a first solve: before one it crashes
        self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT


def make_in_place(solver: str, pattern: np.ndarray, eps: float, P_pattern: np.ndarray | None = None,
                  eq_rows: np.ndarray | None = None) -> InPlaceSolver | None:
    """The persistent solver of that name, or None where there is none (use ``qpsolvers``).
    ``eq_rows``: rows that are always equalities or free (``ProxqpInPlace``)."""
    if solver == "osqp":
        return OsqpInPlace(pattern, eps, P_pattern)
    if solver == "proxqp":
        return ProxqpInPlace(pattern.shape[1], pattern.shape[0], eps, eq_rows)
    return None
