"""The problem a continuation method works on: an autonomous ODE x' = f(x, p).

``railhunt.continuation`` knows nothing about railways.  Everything in it takes a
:class:`Problem`, which wraps a CasADi ``Function`` ``rhs(x[n], p[m]) -> xdot[n]`` with
named parameters, a reference state and reference parameter values.  Methods choose
the parameter they vary by name (``par="speed"``).

Derivatives (Jacobians, Hessian-vector products, multilinear forms) are taken from the
CasADi expression graph by AD.  The graph is rebuilt with SX symbols when ``rhs``
supports it (fast virtual machine, full expansion) and with MX symbols otherwise
(e.g. for ``casadi.external`` functions loaded from compiled C).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Sequence

import casadi as ca
import numpy as np

__all__ = ["Problem"]


@dataclass(frozen=True, eq=False)
class Problem:
    """An autonomous ODE ``x' = rhs(x, p)``.

    Parameters
    ----------
    rhs : casadi.Function
        ``(x[n], p[m]) -> xdot[n]``; both inputs dense column vectors.
    x0 : array (n,)
        Reference state (e.g. a known or guessed equilibrium).
    p0 : array (m,)
        Reference parameter values.
    par_names : sequence of str, length m
        Names of the entries of ``p``.
    state_names : sequence of str, length n, optional
        Names of the states (for reports); defaults to ``x0 … x{n-1}``.
    compiled_rhs : object, optional
        The same ``rhs`` compiled to C, as :func:`railhunt.continuation.native_rk4.load_rhs`
        takes it (e.g. :class:`railhunt.model.codegen.CFunction`): loops that evaluate ``f``
        many times (the RK4 of :func:`~railhunt.continuation.simulate.simulate`) then run in C.
        Never used for derivatives.
    """

    rhs: ca.Function
    x0: np.ndarray
    p0: np.ndarray
    par_names: tuple[str, ...]
    state_names: tuple[str, ...] = field(default=())
    compiled_rhs: object = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.rhs.n_in() != 2 or self.rhs.n_out() < 1:
            raise ValueError(f"rhs must be a Function (x, p) -> xdot, got {self.rhs.n_in()} inputs")
        n, m = self.rhs.size1_in(0), self.rhs.size1_in(1)
        x0 = np.asarray(self.x0, dtype=float).reshape(-1)
        p0 = np.asarray(self.p0, dtype=float).reshape(-1)
        if x0.size != n:
            raise ValueError(f"x0 has {x0.size} entries, rhs expects {n}")
        if p0.size != m:
            raise ValueError(f"p0 has {p0.size} entries, rhs expects {m}")
        if len(self.par_names) != m:
            raise ValueError(f"par_names has {len(self.par_names)} names, rhs has {m} parameters")
        names = tuple(self.state_names) or tuple(f"x{i}" for i in range(n))
        if len(names) != n:
            raise ValueError(f"state_names has {len(names)} names, rhs has {n} states")
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "p0", p0)
        object.__setattr__(self, "par_names", tuple(self.par_names))
        object.__setattr__(self, "state_names", names)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_callable(
        cls,
        f: Callable[[ca.SX, ca.SX], object],
        n: int,
        par_names: Sequence[str],
        x0: Sequence[float] | None = None,
        p0: Sequence[float] | None = None,
        state_names: Sequence[str] = (),
    ) -> "Problem":
        """Build a problem from a Python function ``f(x, p)`` written with CasADi operations.

        ``f`` receives SX column vectors ``x`` (n,) and ``p`` (m,) and returns an SX vector
        or a list of n scalar expressions.
        """
        m = len(par_names)
        x = ca.SX.sym("x", n)
        p = ca.SX.sym("p", m)
        out = f(x, p)
        if isinstance(out, (list, tuple)):
            out = ca.vertcat(*out)
        rhs = ca.Function("rhs", [x, p], [out], ["x", "p"], ["xdot"])
        return cls(rhs, np.zeros(n) if x0 is None else x0, np.zeros(m) if p0 is None else p0,
                   tuple(par_names), tuple(state_names))

    # ------------------------------------------------------------------ basic facts
    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.rhs.size1_in(0))

    @property
    def m(self) -> int:
        """Number of parameters."""
        return int(self.rhs.size1_in(1))

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in ``p``; ValueError naming the known ones otherwise."""
        try:
            return self.par_names.index(name)
        except ValueError:
            raise ValueError(f"unknown parameter {name!r}; this problem has {list(self.par_names)}") from None

    def params(self, **values: float) -> np.ndarray:
        """``p0`` with the named entries replaced."""
        p = self.p0.copy()
        for k, v in values.items():
            p[self.index(k)] = float(v)
        return p

    def with_params(self, **values: float) -> "Problem":
        """A copy of the problem with other reference parameter values."""
        return Problem(self.rhs, self.x0, self.params(**values), self.par_names, self.state_names, self.compiled_rhs)

    def with_x0(self, x0: Sequence[float]) -> "Problem":
        """A copy of the problem with another reference state."""
        return Problem(self.rhs, np.asarray(x0, float), self.p0, self.par_names, self.state_names, self.compiled_rhs)

    # ------------------------------------------------------------------ symbolics
    @cached_property
    def symbols(self) -> tuple[ca.SX | ca.MX, ca.SX | ca.MX, ca.SX | ca.MX]:
        """``(x, p, f)``: symbols and the right-hand-side expression (SX when possible)."""
        try:
            x = ca.SX.sym("x", self.n)
            p = ca.SX.sym("p", self.m)
            f = self.rhs(x, p)
        except Exception:  # functions without SX evaluation (external, MX-only)
            x = ca.MX.sym("x", self.n)
            p = ca.MX.sym("p", self.m)
            f = self.rhs(x, p)
        return x, p, f

    @cached_property
    def jac_x_function(self) -> ca.Function:
        """CasADi Function ``(x, p) -> df/dx`` (n, n)."""
        x, p, f = self.symbols
        return ca.Function("jac_x", [x, p], [ca.jacobian(f, x)], ["x", "p"], ["jac_x"])

    @cached_property
    def jac_p_function(self) -> ca.Function:
        """CasADi Function ``(x, p) -> df/dp`` (n, m)."""
        x, p, f = self.symbols
        return ca.Function("jac_p", [x, p], [ca.jacobian(f, p)], ["x", "p"], ["jac_p"])

    # ------------------------------------------------------------------ numeric evaluation
    def f(self, x: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """Right-hand side at ``x`` (n,) and ``p`` (m,; default ``p0``) as a numpy array (n,)."""
        return np.asarray(self.rhs(x, self.p0 if p is None else p), dtype=float).reshape(-1)

    def jac_x(self, x: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """Dense ``df/dx`` (n, n)."""
        return np.asarray(self.jac_x_function(x, self.p0 if p is None else p), dtype=float)

    def jac_p(self, x: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """Dense ``df/dp`` (n, m)."""
        return np.asarray(self.jac_p_function(x, self.p0 if p is None else p), dtype=float).reshape(self.n, self.m)
