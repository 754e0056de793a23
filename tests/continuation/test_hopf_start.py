"""Start of a periodic branch at a Hopf point: amplitude in one state's units, unreliable l1.

Systems (planar, rotationally symmetric, so the cycles are circles ``r = A`` whose
parameter value is known in closed form):

* Stuart–Landau with the second state in other units, ``Y = 1000 y``:
  ``x' = r x - y - (x^2 + y^2) x``, ``y' = x + r y - (x^2 + y^2) y``; cycles ``r = A^2``,
  period 2 pi (Kuznetsov, *Elements of Applied Bifurcation Theory*, 3rd ed., Section 3.4).
* A smoothed dead band, only C¹ in the limit ``eps -> 0``:
  ``x' = mu x - y - h(r) x``, ``y' = x + mu y - h(r) y`` with ``r' = (mu - h(r)) r``, so the
  cycle of radius ``A`` sits at ``mu = h(A)`` exactly.  With
  ``h(r) = sqrt(r^2 + eps^2) - eps`` (a smoothed ``|r|``), ``h ≈ r^2 / (2 eps)`` near 0:
  ``l1 = -1/eps`` (normalisation ``q^H q = 1``; ``2 sigma / omega`` in the hopf module's
  docstring), huge for small ``eps``, and the l1 prediction ``p - p_H ≈ 1/eps * eps_nf^2``
  is off by orders of magnitude.  Subtracting ``r^2 / eps / (1 + (r / eps)^2)`` turns
  the sign of l1 (subcritical near 0) while ``h(r) ≈ r - 2 eps > 0`` at finite
  amplitude: l1 then points to the wrong side.
"""
import json

import casadi as ca
import numpy as np
import pytest

from railhunt.continuation.branch import ContinuationSettings, PseudoArclength, start_from_hopf, trace
from railhunt.continuation.hopf import solve_hopf
from railhunt.continuation.problem import Problem

EPS = 1e-6


def stuart_landau_in_mixed_units() -> Problem:
    def f(x, p):
        y = x[1] / 1000.0
        q = x[0] ** 2 + y**2
        return [p[0] * x[0] - y - q * x[0], 1000.0 * (x[0] + p[0] * y - q * y)]

    return Problem.from_callable(f, 2, ["r"], p0=[0.0], state_names=["x", "Y"])


def dead_band(sign_flip: bool) -> tuple[Problem, callable]:
    def h(r2, sqrt):
        base = sqrt(r2 + EPS**2) - EPS
        return base - (r2 / EPS) / (1 + r2 / EPS**2) if sign_flip else base

    def f(x, p):
        hr = h(x[0] ** 2 + x[1] ** 2, ca.sqrt)
        return [p[0] * x[0] - x[1] - hr * x[0], x[0] + p[0] * x[1] - hr * x[1]]

    return Problem.from_callable(f, 2, ["mu"], p0=[0.0]), lambda A: h(A**2, np.sqrt)


@pytest.mark.parametrize("state, size", [("x", 0.2), ("Y", 200.0)])
def test_amplitude_in_one_states_units(state, size):
    P = stuart_landau_in_mixed_units()
    h = solve_hopf(P, "r", [0.01], [0.0, 0.0], 1.0)
    assert h.value == pytest.approx(0.0, abs=1e-12) and h.period == pytest.approx(2 * np.pi, abs=1e-10)
    assert json.loads(json.dumps(h.to_json()))["period"] == h.period
    start = start_from_hopf(P, h, amplitude=(state, size))
    assert start.converged, start.message
    assert start.crossing_speed == pytest.approx(h.crossing_speed, rel=1e-12)
    assert json.loads(json.dumps(start.to_json()))["orbit"]["period"] == start.orbit.period
    o = start.orbit
    # x = A cos, Y = 1000 A sin: the named state's maximum is the amplitude asked for
    assert o.x0[P.state_names.index(state)] == pytest.approx(size, rel=1e-9)
    # exact up to the flow's accuracy (CVODES, rtol 1e-10, over a period of 2 pi): 1.4e-9 on an AMD EPYC
    assert o.p[0] == pytest.approx(0.2**2, abs=1e-8) and start.side == 1
    assert o.period == pytest.approx(2 * np.pi, abs=1e-8)
    assert "unreliable" not in start.message  # l1 = -2 predicts the side and size well here
    # the metric and the phase condition in each state's own units (x in 1, Y in 1000): with the
    # section in raw units the orbit slides along itself and the branch stops after two steps
    method = PseudoArclength(x_scale=(1.0, 1000.0), scaled_phase=True)
    br = trace(P, start, method, ContinuationSettings(ds=0.05, max_steps=5))
    assert len(br) == 6 and np.all(np.diff(br.p) > 0)


def test_bad_amplitude_states_are_named():
    P = stuart_landau_in_mixed_units()
    h = solve_hopf(P, "r", [0.01], [0.0, 0.0], 1.0)
    with pytest.raises(ValueError, match="'z'"):
        start_from_hopf(P, h, amplitude=("z", 0.1))
    with pytest.raises(ValueError, match="-0.1"):
        start_from_hopf(P, h, amplitude=("x", -0.1))


@pytest.mark.parametrize("sign_flip", [False, True], ids=["l1_huge", "l1_wrong_sign"])
def test_start_with_an_unreliable_l1(sign_flip):
    P, h_of = dead_band(sign_flip)
    h = solve_hopf(P, "mu", [0.001], [0.0, 0.0], 1.0)
    assert h.converged and h.value == pytest.approx(0.0, abs=1e-12)
    assert h.l1 == pytest.approx(1 / EPS if sign_flip else -1 / EPS, rel=1e-6)
    A = 0.1
    for amplitude in (("x0", A), A):  # the named state, and the bare-float form with its fallback
        start = start_from_hopf(P, h, amplitude=amplitude)
        assert start.converged, start.message
        assert start.side == 1
        r = np.linalg.norm(start.orbit.x0)
        assert r == pytest.approx(A, rel=1e-9)
        assert start.orbit.p[0] == pytest.approx(h_of(A), abs=1e-9)
        assert "l1 is unreliable" in start.message
        assert abs(start.predicted_dp) > 100 * start.orbit.p[0] or np.sign(start.predicted_dp) == -1
