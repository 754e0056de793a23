"""Pseudo-arclength continuation of equilibria: folds, branch points and Hopf points on textbook systems."""
import math

import numpy as np
import pytest

from railhunt.continuation.curve import CurveSettings
from railhunt.continuation.equilibrium_branch import EquilibriumSettings, continue_equilibria
from railhunt.continuation.problem import Problem

def test_s_shaped_branch_turns_through_both_folds_at_the_closed_form():
    # x' = mu + x - x^3: f_x = 1 - 3x^2 = 0 at x = -+1/sqrt3, where mu = +-2/(3 sqrt3)
    P = Problem.from_callable(lambda x, p: [p[0] + x[0] - x[0] ** 3], 1, ["mu"], x0=[-1.5], p0=[-1.875])
    b = continue_equilibria(P, "mu", settings=EquilibriumSettings(p_min=-2, p_max=2,
                                                                  curve=CurveSettings(ds=0.05, ds_max=0.2)))
    assert b.kind == "equilibrium" and b.status == "p_bound"
    folds = b.special("fold")
    assert [sp.status for sp in folds] == ["converged", "converged"] and not b.special("hopf")
    assert not b.special("branch_point")  # det [f_x f_mu; t] keeps its sign through a fold
    mu_c = 2 / (3 * math.sqrt(3))
    np.testing.assert_allclose([folds[0].p, folds[1].p], [mu_c, -mu_c], atol=1e-12)
    np.testing.assert_allclose([folds[0].x0[0], folds[1].x0[0]], [-1 / math.sqrt(3), 1 / math.sqrt(3)], atol=1e-7)
    assert all(sp.precision < 1e-10 for sp in folds)
    # the branch went through the middle (unstable) part: x covers [-1.5, 1.5] and mu goes back
    assert b.x0[:, 0].min() <= -1.4 and b.x0[:, 0].max() >= 1.4
    assert np.any(np.diff(b.p) < 0) and np.any(np.diff(b.p) > 0)
    # stability: f_x = 1 - 3x^2 < 0 outside the folds only
    np.testing.assert_array_equal(b.stable, 1 - 3 * b.x0[:, 0] ** 2 < 0)


def test_pitchfork_branch_point_on_the_trivial_branch():
    # x' = mu x - x^3: the trivial branch x = 0 meets x^2 = mu at mu = 0 (a simple branch point, not a fold)
    P = Problem.from_callable(lambda x, p: [p[0] * x[0] - x[0] ** 3], 1, ["mu"], x0=[0.0], p0=[-1.0])
    b = continue_equilibria(P, "mu", settings=EquilibriumSettings(p_min=-1, p_max=1))
    bps = b.special("branch_point")
    assert len(bps) == 1 and bps[0].status == "converged" and not b.special("fold")
    assert abs(bps[0].p) < 1e-9 and abs(bps[0].x0[0]) < 1e-12
    assert np.all(np.abs(b.x0) < 1e-12)  # it stayed on the trivial branch


def test_brusselator_hopf_point_on_the_equilibrium_branch():
    # Brusselator x' = a - (b+1) x + x^2 y, y' = b x - x^2 y: equilibrium (a, b/a), trace b - 1 - a^2,
    # det a^2: Hopf at b = 1 + a^2 with omega = a (Strogatz, Nonlinear Dynamics and Chaos, Sec. 8.3, the Brusselator)
    P = Problem.from_callable(lambda x, p: [p[0] - (p[1] + 1) * x[0] + x[0] ** 2 * x[1], p[1] * x[0] - x[0] ** 2 * x[1]],
                              2, ["a", "b"], x0=[1.5, 1.0], p0=[1.5, 1.5])
    b = continue_equilibria(P, "b", settings=EquilibriumSettings(p_min=0.5, p_max=5))
    hopf = b.special("hopf")
    assert len(hopf) == 1 and hopf[0].status == "converged"
    assert hopf[0].p == pytest.approx(1 + 1.5**2, abs=1e-10)
    assert hopf[0].period == pytest.approx(2 * math.pi / 1.5, rel=1e-10)
    np.testing.assert_allclose(b.x0[:, 0], 1.5, atol=1e-10)
    np.testing.assert_array_equal(b.stable, b.p < 1 + 1.5**2)


def test_hopf_point_stopped_at_the_newton_noise_floor_is_limited():
    # the same Brusselator Hopf point (Strogatz, Sec. 8.3: b = 1 + a^2) with a Newton tolerance below round-off:
    # Newton ends at its noise floor (residual ~1e-15 > tol), so the point is located as well as the evaluation
    # allows, not to tol: "limited", its precision from the residual actually reached
    from railhunt.continuation.newton import NewtonSettings
    P = Problem.from_callable(lambda x, p: [p[0] - (p[1] + 1) * x[0] + x[0] ** 2 * x[1], p[1] * x[0] - x[0] ** 2 * x[1]],
                              2, ["a", "b"], x0=[1.5, 1.0], p0=[1.5, 1.5])
    newton = NewtonSettings(tol=1e-18, floor_factor=1e4, damping=False)
    b = continue_equilibria(P, "b", settings=EquilibriumSettings(p_min=0.5, p_max=5, hopf_newton=newton))
    hopf = b.special("hopf")
    assert len(hopf) == 1 and hopf[0].status == "limited" and hopf[0].located
    assert "noise floor" in hopf[0].message
    assert newton.tol < hopf[0].precision < 1e-12
    assert abs(hopf[0].p - (1 + 1.5**2)) <= hopf[0].precision


def test_settings_validation_shows_bad_value():
    with pytest.raises(ValueError, match="'saddle'"):
        EquilibriumSettings(detect=("saddle",))
    with pytest.raises(ValueError, match="p_min=2"):
        EquilibriumSettings(p_min=2, p_max=1)
