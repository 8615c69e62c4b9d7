"""The math core against independent computations: symmetry, closed forms, finite differences."""
import math

import pytest

from tmr_core.controllers import (KinematicParams, fixed_time_bound,
                                  kinematic_control, phi)
from tmr_core.mathfn import rk4, sig, substeps
from tmr_core.params import check_fxznn_exponents, check_value
from tmr_core.reference import FigureEightParams, figure_eight, unwrap_near
from tmr_core.sources import disturbance, noise


def test_sig_values():
    assert sig(4.0, 0.5) == pytest.approx(2.0)
    assert sig(-8.0, 1.0 / 3.0) == pytest.approx(-2.0)
    assert sig(0.0, 0.4) == 0.0
    assert sig(-3.0, 1.0) == -3.0
    assert sig(-2.0, 2.0) == -4.0  # keeps the sign, unlike (-2)**2


def test_phi_is_odd_and_strictly_increasing():
    grid = [s * 10.0 ** k for k in range(-8, 3) for s in (1.0, 2.5, 5.0)]
    grid = sorted([-g for g in grid] + [0.0] + grid)
    values = [phi(e) for e in grid]
    for e, v in zip(grid, values):
        assert phi(-e) == -v
    assert all(b > a for a, b in zip(values, values[1:]))


def test_phi_closed_form_for_paper_values():
    # l1 = 1.5, l2 = 2, g1 = 1, g2 = 0.1, g3 = 10 at e = 4: (8 + 0.1 * 4**(1/3))**2 + 40
    assert phi(4.0) == pytest.approx((8.0 + 0.1 * 4.0 ** (1.0 / 3.0)) ** 2 + 40.0, rel=1e-14)


def test_fixed_time_bound_paper_value():
    # 1/(150 * 1 * (3 - 1)) + 1/(150 * 0.01 * (1 - 2/3)) = 1/300 + 2
    assert fixed_time_bound() == pytest.approx(1.0 / 300.0 + 2.0, rel=1e-12)
    assert round(fixed_time_bound(), 3) == 2.003


def _central(f, t, h=1e-5):
    return (f(t + h) - f(t - h)) / (2.0 * h)


@pytest.mark.parametrize("t", [0.0, 3.7, 15 * math.pi - 0.3, 50.0, 77.7, 119.0])
def test_reference_against_finite_differences(t):
    p = FigureEightParams()
    xd = lambda s: figure_eight(s, p)[0]
    yd = lambda s: figure_eight(s, p)[1]
    _, _, theta_d, v_d, omega_d, dv_d, domega_d = figure_eight(t, p)
    dx, dy = _central(xd, t), _central(yd, t)
    assert v_d == pytest.approx(math.hypot(dx, dy), rel=1e-8)
    assert theta_d == pytest.approx(math.atan2(dy, dx), abs=1e-8)
    theta_c = lambda s: unwrap_near(figure_eight(s, p)[2], theta_d)
    assert omega_d == pytest.approx(_central(theta_c, t), abs=1e-7)
    assert dv_d == pytest.approx(_central(lambda s: figure_eight(s, p)[3], t), abs=1e-7)
    assert domega_d == pytest.approx(_central(lambda s: figure_eight(s, p)[4], t), abs=1e-7)


def test_reference_heading_jumps_where_the_paper_says():
    p = FigureEightParams()
    jumps = []
    prev = figure_eight(0.0, p)[2]
    for k in range(1, 120001):
        th = figure_eight(k * 1e-3, p)[2]
        if abs(th - prev) > math.pi:
            jumps.append(k * 1e-3)
        prev = th
    assert [round(j / math.pi, 2) for j in jumps] == [15.0, 25.0]


def test_unwrap_near():
    assert unwrap_near(-3.1, 3.1) == pytest.approx(-3.1 + 2 * math.pi)
    assert unwrap_near(0.2, 12.7) == pytest.approx(0.2 + 4 * math.pi)


def _unicycle(t):
    """A skid-free robot path with closed-form heading and velocities: x = t, y = 0.5 sin t."""
    dx, dy = 1.0, 0.5 * math.cos(t)
    ddy = -0.5 * math.sin(t)
    theta = math.atan2(dy, dx)
    v = math.hypot(dx, dy)
    omega = ddy * dx / (dx * dx + dy * dy)
    return t, 0.5 * math.sin(t), theta, v, omega


@pytest.mark.parametrize("t", [0.3, 2.0, 7.5, 40.0])
def test_kinematic_derivatives_against_finite_differences(t):
    p = KinematicParams()
    ref = FigureEightParams()

    def law(s):
        x, y, theta, v, omega = _unicycle(s)
        return kinematic_control(x, y, theta, *figure_eight(s, ref), v, omega, p)

    out = law(t)
    assert out[2] == pytest.approx(_central(lambda s: law(s)[0], t), rel=1e-7, abs=1e-8)
    assert out[3] == pytest.approx(_central(lambda s: law(s)[1], t), rel=1e-7, abs=1e-8)


def test_kinematic_errors_in_robot_frame():
    # robot at (1, 2) heading pi/2; target at (1, 5): 3 m straight ahead
    out = kinematic_control(1.0, 2.0, math.pi / 2, 1.0, 5.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0,
                            0.0, 0.0)
    assert out[4] == pytest.approx(3.0)
    assert out[5] == pytest.approx(0.0, abs=1e-15)
    assert out[6] == 0.0


def test_rk4_matches_exponential_and_substeps():
    x = rk4(lambda t, s: (-2.0 * s[0],), 0.0, (1.0,), 1.0, 1000)
    assert x[0] == pytest.approx(math.exp(-2.0), rel=1e-12)
    assert substeps(1e-3, 1e-4) == 10
    assert substeps(1e-4, 1e-4) == 1
    assert substeps(1.5e-4, 1e-4) == 2


def test_sources():
    assert disturbance(0.0) == (4.0, 2.0, 1.0)
    assert disturbance(1.3, 0.0) == (0.0, 0.0, 0.0)
    assert noise(0.0, 1) == (1.0, 1.0)
    assert noise(0.5, 0) == (0.0, 0.0)
    assert noise(1.0, 3) == pytest.approx((-0.5, -0.5))
    with pytest.raises(ValueError, match="noise kind 9"):
        noise(0.0, 9)


def test_parameter_checks():
    assert check_value("m", 150.0, "positive") is None
    assert "m = -1.0" in check_value("m", -1.0, "positive")
    assert "not finite" in check_value("m", float("nan"), "positive")
    assert "(0, 1)" in check_value("alpha1", 1.0, "open01")
    assert check_fxznn_exponents(1.5, 2.0) == []
    assert any("l1 l2" in p for p in check_fxznn_exponents(1.2, 0.5))
    assert any("l2 (1 - 1/l1)" in p for p in check_fxznn_exponents(3.0, 2.0))


def test_slave_accessors_compiled_per_variable_list():
    from tmr_core.slave import _accessor

    class Obj:
        pass

    o = Obj()
    _accessor(("a", "b", "c"), "set")(o, [1.0, 2.0, 3.0])
    assert (o.a, o.b, o.c) == (1.0, 2.0, 3.0)
    assert _accessor(("c", "a"), "get")(o) == [3.0, 1.0]
    assert _accessor(("b",), "get")(o) == [2.0]
    _accessor(("b",), "set")(o, [5.0])
    assert o.b == 5.0
    assert _accessor((), "get")(o) == []
    _accessor((), "set")(o, [])
    with pytest.raises(ValueError):
        _accessor(("a", "b"), "set")(o, [1.0])  # length mismatch is an error, not a partial set
    with pytest.raises(ValueError, match="not an identifier"):
        _accessor(("a); import os; (b",), "get")
