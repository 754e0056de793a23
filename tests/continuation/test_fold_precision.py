"""A fold located with a fixed-step integrator claims no false precision (issue 12, item 1).

The fold's reported ``precision`` includes the discretisation error of the flow, estimated
from one shooting residual at the located fold on a finer integration (RK4 with twice the
steps, CVODES at rtol/100): to first order the fold moves by ``|psi . dG| / |psi . G_p|``
under that change ``dG`` of the residual (``psi`` the left null vector of ``G_x``).

Test system: the subcritical Hopf normal form ``r' = mu r + r^3 - r^5, theta' = 1`` in
Cartesian coordinates.  Its cycles have ``mu + r^2 - r^4 = 0``, which as a quadratic in
``r^2`` has the double root ``r^2 = 1/2`` at ``mu = -1/4``: the fold of cycles is at
``mu = -1/4`` exactly, with period ``2 pi`` (e.g. Kuznetsov, *Elements of Applied Bifurcation
Theory*, 3rd ed., 2004, Sec. 3.5 and Example 3.2 on the quintic normal form; Strogatz,
*Nonlinear Dynamics and Chaos*, 2nd ed., Sec. 8.2, Example 8.2.1 for the r^3 - r^5 form).
A fixed-step RK4 shooting of it has its own fold, off -1/4 by O(h^4); that is the true
error the precision has to cover.
"""
import numpy as np
import pytest

from railhunt.continuation.branch import ContinuationSettings, start_from_hopf, trace
from railhunt.continuation.events import EventSample, locate_event
from railhunt.continuation.floquet import floquet
from railhunt.continuation.integrators import CompiledRK4Flow, FlowMap, IntegratorSettings, flow_map
from railhunt.continuation.problem import Problem
from railhunt.continuation.shooting import ShootingSettings

MU_FOLD = -0.25  # closed form: mu + r^2 - r^4 = 0 has a double root r^2 = 1/2 at mu = -1/4


def _g(x: np.ndarray, mu: float) -> float:
    r2 = x[0] ** 2 + x[1] ** 2
    return mu + r2 - r2 ** 2


def subcritical() -> Problem:
    """r' = mu r + r^3 - r^5, theta' = 1 in Cartesian coordinates."""
    def f(x, p):
        r2 = x[0] ** 2 + x[1] ** 2
        g = p[0] + r2 - r2 ** 2
        return [g * x[0] - x[1], x[0] + g * x[1]]

    return Problem.from_callable(f, 2, ["mu"], p0=[0.0])


def hopf_at_origin():
    # J = [[0, -1], [1, 0]] at mu = 0, J q = i q; the cubic term makes it subcritical (l1 > 0)
    import types
    return types.SimpleNamespace(par="mu", p=np.array([0.0]), x=np.zeros(2), omega=1.0,
                                 q=np.array([1.0, -1.0j]) / np.sqrt(2), l1=2.0)


class _Compiled:
    """Stands in for a compiled CasADi function (``railhunt.model.codegen.CFunction``): numpy buffers + call()."""

    def __init__(self, fn, n_out: int) -> None:
        self.inputs = [np.zeros(2), np.zeros(1)]
        self.outputs = [np.zeros(n_out)]
        self._fn = fn

    def call(self) -> None:
        self.outputs[0][:] = self._fn(self.inputs[0], self.inputs[1][0])


def _rhs(x: np.ndarray, mu: float) -> np.ndarray:
    g = _g(x, mu)
    return np.array([g * x[0] - x[1], x[0] + g * x[1]])


def _jac(x: np.ndarray, mu: float) -> np.ndarray:
    g = _g(x, mu)
    r2 = x[0] ** 2 + x[1] ** 2
    gx, gy = 2 * x[0] * (1 - 2 * r2), 2 * x[1] * (1 - 2 * r2)
    J = np.array([[g + x[0] * gx, -1 + x[0] * gy], [1 + x[1] * gx, g + x[1] * gy]])
    return J.ravel(order="F")  # column-major, as CompiledRK4Flow reads it


def compiled_flow(P: Problem, steps: int) -> CompiledRK4Flow:
    return CompiledRK4Flow(P, IntegratorSettings(method="rk4", steps=steps), _Compiled(_rhs, 2), _Compiled(_jac, 4))


class PlainFlow:
    """A user flow with the FlowMap interface but no ``refined()``."""

    def __init__(self, flow) -> None:
        self._flow, self.settings = flow, flow.settings

    def __call__(self, x0, tau, p):
        return self._flow(x0, tau, p)

    def jacobian(self, x0, tau, p, par=None):
        return self._flow.jacobian(x0, tau, p, par)

    def sample(self, x0, tau, p, n_samples):
        return self._flow.sample(x0, tau, p, n_samples)


def fold_with(sh: ShootingSettings):
    P = subcritical()
    start = start_from_hopf(P, hopf_at_origin(), amplitude=0.1, settings=sh)
    assert start.converged
    br = trace(P, start, settings=ContinuationSettings(ds=0.02, ds_max=0.1, max_steps=60, p_min=-1.0, p_max=0.5,
                                                       amplitude_max=1.2, shooting=sh))
    folds = br.special("fold")
    assert len(folds) == 1, br.special_points
    return folds[0]


# measured (this commit): 20 / 40 / 80 steps: |mu_fold + 1/4| = 1.21e-4 / 6.97e-6 / 4.17e-7, the fold moves by
# 1.14e-4 / 6.55e-6 / 3.91e-7 on twice the steps, precision 3.6e-4 / 2.1e-5 / 1.25e-6 (3.0 times the error);
# before, every one claimed 2.25e-10 (the Newton tolerance through psi)
@pytest.mark.parametrize("steps", [20, 40, 80])
def test_rk4_fold_precision_covers_the_discretisation_error(steps):
    fold = fold_with(ShootingSettings(integrator=IntegratorSettings(method="rk4", steps=steps)))
    error = abs(fold.p - MU_FOLD)
    assert error > 1e-8  # the RK4 fold really is off the ODE's fold
    assert error <= fold.precision <= 100 * error  # honest, and not absurdly pessimistic
    assert fold.status == "limited" and fold.located  # event_p_tol 1e-10 is out of reach
    assert "discretisation error of the flow" in fold.message and f"{2 * steps} instead of {steps} RK4" in fold.message
    assert fold.period == pytest.approx(2 * np.pi, rel=1e-2)


def test_rk4_error_falls_at_fourth_order():
    err = [abs(fold_with(ShootingSettings(integrator=IntegratorSettings(method="rk4", steps=s))).p - MU_FOLD)
           for s in (20, 40)]
    assert 10 < err[0] / err[1] < 25  # 2^4 = 16


def test_tight_cvodes_fold_precision_stays_small():
    fold = fold_with(ShootingSettings(integrator=IntegratorSettings(rtol=1e-12, atol=1e-12)))
    error = abs(fold.p - MU_FOLD)
    assert error <= fold.precision < 1e-9
    assert fold.located


def test_compiled_rk4_user_flow_is_refined_like_the_built_in_rk4():
    P = subcritical()
    flow = compiled_flow(P, 20)
    fine = flow.refined()
    assert isinstance(fine, CompiledRK4Flow) and fine.settings.steps == 40
    x0, p = np.array([0.7, 0.1]), np.array([-0.2])
    ref = flow_map(P, IntegratorSettings(method="rk4", steps=40))
    np.testing.assert_allclose(fine(x0, 6.0, p), ref(x0, 6.0, p), rtol=0, atol=1e-13)
    built_in = fold_with(ShootingSettings(integrator=IntegratorSettings(method="rk4", steps=20)))
    user = fold_with(ShootingSettings(flow=flow))
    assert user.p == pytest.approx(built_in.p, abs=1e-9)
    assert user.precision == pytest.approx(built_in.precision, rel=1e-3)
    assert abs(user.p - MU_FOLD) <= user.precision and user.status == "limited"


def test_user_flow_without_refined_skips_the_estimate_and_says_so():
    P = subcritical()
    fold = fold_with(ShootingSettings(flow=PlainFlow(compiled_flow(P, 20))))
    assert "not estimated" in fold.message and "no refined()" in fold.message
    assert fold.located and fold.precision < 1e-8  # only the old bound: the estimate is missing, and says so


def test_flow_map_refined_settings():
    P = subcritical()
    cv = FlowMap(P, IntegratorSettings(rtol=1e-8, atol=1e-10)).refined()
    assert cv.settings.rtol == pytest.approx(1e-10) and cv.settings.atol == pytest.approx(1e-12)
    assert cv is flow_map(P, cv.settings)  # the cached instance
    assert flow_map(P, IntegratorSettings(method="rk4", steps=30)).refined().settings.steps == 60


# ------------------------------------------------------------------ locate_event's final_error hook
def _sample(sigma: float) -> EventSample:
    """A fold along a chord: ``dp/ds = 0.5 - sigma``, ``p = -(sigma - 0.5)^2``, extremal at sigma = 0.5."""
    fl = floquet(np.diag([1.0, 0.5, 0.3]), np.array([1.0, 0.0, 0.0]))
    return EventSample(p=-(sigma - 0.5) ** 2, x0=np.array([sigma, 0.0, 0.0]), period=1.0, tangent_p=0.5 - sigma,
                       floquet=fl)


@pytest.mark.parametrize("extra, status", [(1e-6, "limited"), (1e-14, "converged"), (np.nan, "converged")])
def test_final_error_widens_the_precision_and_the_status_follows(extra, status):
    seen = []

    def final(best):
        seen.append(best)
        return extra, "discretisation error (model)" if np.isfinite(extra) else "not estimated (model)"

    sp = locate_event("fold", _sample, _sample(0.0), _sample(1.0), index=1, p_tol=1e-12, chord_length=1.0,
                      final_error=final)
    plain = locate_event("fold", _sample, _sample(0.0), _sample(1.0), index=1, p_tol=1e-12, chord_length=1.0)
    assert len(seen) == 1 and sp.status == status
    assert sp.p == plain.p  # the estimate never moves the location
    if status == "limited":
        assert sp.precision == extra and "limited by the integration error" in sp.message
        assert "discretisation error (model)" in sp.message
    else:
        assert sp.precision == (max(plain.precision, extra) if np.isfinite(extra) else plain.precision) <= 1e-12
        assert ("not estimated (model)" in sp.message) == (not np.isfinite(extra))
