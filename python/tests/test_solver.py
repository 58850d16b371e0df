"""The LM solver from Python: a residual function over numpy arrays, and BAL files."""

import os
import pathlib

import numpy as np
import pytest

import badet

DATA = pathlib.Path(os.environ.get("BADET_DATA_DIR", pathlib.Path(__file__).resolve().parents[3] / "shared" / "data"))


def exp_problem():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 2, 40)
    y = 2.0 * np.exp(-1.3 * x) + 0.5 + rng.normal(0, 0.01, x.size)
    return x, y


def test_least_squares_with_and_without_jacobian_agree_with_the_normal_equations_optimum():
    x, y = exp_problem()

    def fun(p):
        return y - (p[0] * np.exp(p[1] * x) + p[2])

    def jac(p):
        e = np.exp(p[1] * x)
        return np.column_stack([-e, -p[0] * x * e, -np.ones_like(x)])

    a = badet.solver.least_squares(fun, np.array([1.0, 0.0, 0.0]), jac, function_tolerance=1e-14)
    b = badet.solver.least_squares(fun, [1.0, 0.0, 0.0], function_tolerance=1e-14)
    assert a["success"] and b["success"]
    np.testing.assert_allclose(a["x"], b["x"], rtol=1e-6)
    # At the optimum the gradient J^T r vanishes.
    g = jac(a["x"]).T @ fun(a["x"])
    assert np.abs(g).max() < 1e-6
    assert a["cost"] == pytest.approx(0.5 * np.sum(fun(a["x"]) ** 2))
    assert a["x"][0] == pytest.approx(2.0, rel=0.02)


def test_least_squares_robust_loss_and_bounds():
    x = np.linspace(0, 10, 100)
    y = 1.5 * x - 2.0
    y[::5] += 30.0
    fun = lambda p: y - (p[0] * x + p[1])  # noqa: E731
    plain = badet.solver.least_squares(fun, [0.0, 0.0])
    robust = badet.solver.least_squares(fun, [0.0, 0.0], loss="cauchy", loss_scale=0.2)
    assert abs(plain["x"][1] + 2.0) > 3.0
    assert robust["x"] == pytest.approx([1.5, -2.0], abs=1e-3)
    bounded = badet.solver.least_squares(fun, [0.0, 0.0], loss="cauchy", loss_scale=0.2,
                                         bounds=([0.0, -1.0], [10.0, 10.0]), function_tolerance=1e-12)
    assert bounded["x"][1] == pytest.approx(-1.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(loss="cauchi"), "loss: unknown name"),
        (dict(linear_solver="qr"), "linear_solver: unknown name"),
        (dict(max_iterations=-1), "max_iterations"),
        (dict(loss="huber", loss_scale=0.0), "loss_scale"),
        (dict(bounds=([0.0], [1.0])), "bounds[0]"),
    ],
)
def test_least_squares_rejects_bad_options(kwargs, message):
    with pytest.raises(ValueError) as info:
        badet.solver.least_squares(lambda p: p - 1.0, [0.0, 0.0], **kwargs)
    assert message in str(info.value)


def test_least_squares_rejects_bad_arrays_and_reports_failures():
    with pytest.raises(ValueError, match="x0"):
        badet.solver.least_squares(lambda p: p, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="x0: must be finite"):
        badet.solver.least_squares(lambda p: p, [np.nan, 1.0])
    with pytest.raises(ValueError, match="fun"):
        badet.solver.least_squares(lambda p: (p - 1.0)[: 1 if p[0] > 0.5 else 2], [0.0, 0.0], lambda p: np.eye(2))
    r = badet.solver.least_squares(lambda p: np.array([np.nan, 0.0]), [0.0, 1.0])
    assert r["status"] == "numerical_failure" and not r["success"]
    with pytest.raises(ZeroDivisionError):
        badet.solver.least_squares(lambda p: np.array([1.0 / 0.0]), [1.0])


def test_solve_bal_on_the_tiny_problem():
    path = DATA / "bal" / "dubrovnik-3-7-pre.txt"
    if not path.exists():
        pytest.skip("BAL data not found (set BADET_DATA_DIR)")
    r = badet.solver.solve_bal(str(path))
    assert r["initial_cost"] == pytest.approx(2.764220e3, rel=1e-6)
    assert r["converged"] and r["cost"] < 1e-10
    assert r["cameras"].shape == (3, 9) and r["points"].shape == (7, 3)
    with pytest.raises(ValueError, match="cannot open"):
        badet.solver.solve_bal(str(path) + ".missing")
