"""Expressions: values and exact derivatives against analytic ones, and refusal of anything
outside the grammar (nothing is ever executed)."""

import math
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexdyn.errors import InputError
from flexdyn.input.expr import Expr, constant, parse

T = np.linspace(0.1, 3.0, 37)

ANALYTIC = {
    "sin(2*t)**2": (lambda t: np.sin(2 * t) ** 2,
                    lambda t: 2 * np.sin(4 * t),
                    lambda t: 8 * np.cos(4 * t)),
    "exp(-t)*t**3": (lambda t: np.exp(-t) * t**3,
                     lambda t: np.exp(-t) * (3 * t**2 - t**3),
                     lambda t: np.exp(-t) * (6 * t - 6 * t**2 + t**3)),
    "where(t<1, t**2, 2*t-1)": (lambda t: np.where(t < 1, t**2, 2 * t - 1),
                                lambda t: np.where(t < 1, 2 * t, 2.0),
                                lambda t: np.where(t < 1, 2.0, 0.0)),
    "sqrt(1 + t**2)": (lambda t: np.sqrt(1 + t**2),
                       lambda t: t / np.sqrt(1 + t**2),
                       lambda t: (1 + t**2) ** -1.5),
    "log(3*t)": (lambda t: np.log(3 * t), lambda t: 1 / t, lambda t: -1 / t**2),
    "min(t**2, 2 - t)": (lambda t: np.minimum(t**2, 2 - t),
                         lambda t: np.where(t**2 <= 2 - t, 2 * t, -1.0),
                         lambda t: np.where(t**2 <= 2 - t, 2.0, 0.0)),
    "max(sin(t), cos(t), 0.5)": (
        lambda t: np.maximum(np.maximum(np.sin(t), np.cos(t)), 0.5),
        lambda t: np.select([np.sin(t) >= np.maximum(np.cos(t), 0.5), np.cos(t) >= 0.5],
                            [np.cos(t), -np.sin(t)], 0.0),
        lambda t: np.select([np.sin(t) >= np.maximum(np.cos(t), 0.5), np.cos(t) >= 0.5],
                            [-np.sin(t), -np.cos(t)], 0.0)),
    "2**t": (lambda t: 2**t, lambda t: np.log(2) * 2**t, lambda t: np.log(2) ** 2 * 2**t),
    "t**2.5": (lambda t: t**2.5, lambda t: 2.5 * t**1.5, lambda t: 3.75 * t**0.5),
    "t**t": (lambda t: t**t, lambda t: t**t * (np.log(t) + 1),
             lambda t: t**t * ((np.log(t) + 1) ** 2 + 1 / t)),
    "tan(t/4)/(1 + t)": (lambda t: np.tan(t / 4) / (1 + t),
                         lambda t: (1 / np.cos(t / 4) ** 2 / 4) / (1 + t)
                         - np.tan(t / 4) / (1 + t) ** 2,
                         None),
    "abs(t - 1)*e + pi": (lambda t: np.abs(t - 1) * math.e + math.pi,
                          lambda t: np.where(t < 1, -math.e, math.e),
                          lambda t: 0 * t),
}


@pytest.mark.parametrize("text", list(ANALYTIC))
def test_values_and_derivatives_match_analytic(text):
    f, d1, d2 = parse(text, "test").derivatives(T)
    exact = ANALYTIC[text]
    np.testing.assert_allclose(f, exact[0](T), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(d1, exact[1](T), rtol=1e-12, atol=1e-14)
    if exact[2] is not None:
        np.testing.assert_allclose(d2, exact[2](T), rtol=1e-12, atol=1e-14)


def test_second_derivative_of_quotient_against_leibniz():
    """d2 of tan(t/4)/(1+t) from the quotient of two jets, checked via f*(1+t) = tan(t/4)."""
    f, d1, d2 = parse("tan(t/4)/(1 + t)", "test").derivatives(T)
    g = parse("tan(t/4)", "test").derivatives(T)
    # (f (1+t))'' = f'' (1+t) + 2 f'
    np.testing.assert_allclose(d2 * (1 + T) + 2 * d1, g[2], rtol=1e-12)


def test_integer_power_of_negative_base_is_exact():
    t = np.array([-2.0, -0.5, 0.0, 1.5])
    f, d1, d2 = parse("t**3 + (t - 1)**(-1)", "test").derivatives(t)
    np.testing.assert_allclose(f, t**3 + 1 / (t - 1))
    np.testing.assert_allclose(d1, 3 * t**2 - 1 / (t - 1) ** 2)
    np.testing.assert_allclose(d2, 6 * t + 2 / (t - 1) ** 3)


def _spinup_exact(t, omega, period):
    w = 2 * np.pi / period
    rising = t < period
    f = np.where(rising, omega / period * (t - np.sin(w * t) / w), omega)
    d1 = np.where(rising, omega / period * (1 - np.cos(w * t)), 0.0)
    d2 = np.where(rising, omega / period * w * np.sin(w * t), 0.0)
    return f, d1, d2


def test_spinup_matches_analytic_on_both_sides():
    t = np.concatenate([np.linspace(0, 14.9, 50), np.linspace(15.0, 30, 20)])
    for got, want in zip(parse("spinup(4, 15)", "test").derivatives(t),
                         _spinup_exact(t, 4.0, 15.0)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)


def test_spinup_across_the_corner():
    """At t = T the rate is C1 (and the analytic second derivative's jump is zero); the
    value at t = T exactly comes from the Omega branch."""
    omega, period, eps = 0.1 * 40, 40.0, 1e-7
    e = parse(f"spinup({omega}, {period})", "test")
    left = e.derivatives(period - eps)
    right = e.derivatives(period + eps)
    at = e.derivatives(period)
    exact_left = _spinup_exact(np.array(period - eps), omega, period)
    assert abs(left[0] - right[0]) < 1e-12
    assert abs(left[1] - right[1]) < 1e-12
    jump = float(right[2] - left[2])
    assert jump == pytest.approx(0.0 - float(exact_left[2]), abs=1e-15)
    assert (float(at[0]), float(at[1]), float(at[2])) == (omega, 0.0, 0.0)


def test_ramp_first_derivative_jumps_by_a_over_T():
    e = parse("ramp(3, 2)", "test")
    f, d1, d2 = e.derivatives(np.array([1.0, 2.0 - 1e-12, 2.0, 5.0]))
    np.testing.assert_allclose(f, [1.5, 3.0, 3.0, 3.0])
    np.testing.assert_allclose(d1, [1.5, 1.5, 0.0, 0.0])
    np.testing.assert_allclose(d2, 0.0)


def test_where_second_derivative_jumps_at_the_switch():
    e = parse("where(t<1, t**2, 2*t-1)", "test")
    _, d1, d2 = e.derivatives(np.array([1 - 1e-9, 1.0]))
    assert d1[0] == pytest.approx(d1[1], abs=1e-8)
    assert (d2[0], d2[1]) == (2.0, 0.0)


@pytest.mark.parametrize("shape", [(), (5,), (2, 3), (0,)])
def test_vectorized_shapes(shape):
    t = np.ones(shape)
    for text in ("3.5", "t", "spinup(4, 15)", "where(t > 2, 1, sin(t))", "t < 2"):
        for array in parse(text, "test").derivatives(t):
            assert array.shape == shape and array.dtype == float


def test_numbers_and_constants():
    assert parse(4, "x").is_constant() and parse(2.5, "x").value(0.0) == 2.5
    assert parse("2*pi + sqrt(4)", "x").is_constant()
    assert not parse("t*0", "x").is_constant()
    assert constant(1.5).derivatives(np.zeros(3))[1].tolist() == [0.0, 0.0, 0.0]
    assert repr(parse(" sin(t) ", "x")) == "Expr('sin(t)')"
    assert isinstance(parse("t", "x"), Expr) and parse("t", "x").text == "t"
    assert parse("0 < t < 1", "x").value(np.array([0.5, 1.5])).tolist() == [1.0, 0.0]


def test_is_identically_zero():
    assert parse(0, "x").is_identically_zero(0, 10)
    assert parse("0*t", "x").is_identically_zero(0, 10)
    assert parse("where(t < 20, 0, t)", "x").is_identically_zero(0, 10)
    assert not parse("where(t < 20, 0, t)", "x").is_identically_zero(0, 30)
    assert not parse("where(t < 10, 0, 1)", "x").is_identically_zero(0, 10)  # endpoint
    assert not parse(1e-200, "x").is_identically_zero(0, 1)
    assert not parse("log(t)", "x").is_identically_zero(0, 1)  # -inf at 0


def test_nan_is_returned_not_raised():
    f, d1, _ = parse("sqrt(t) + log(t - 1)", "x").derivatives(np.array([0.5, 2.0]))
    assert np.isnan(f[0]) and np.isfinite(f[1]) and np.isfinite(d1[1])


FORBIDDEN = [
    ("foo + t", "unknown name 'foo'"),
    ("sinn(t)", "did you mean 'sin'"),
    ("t.real", "attribute access"),
    ("[t][0]", "forbidden syntax"),
    ("(lambda: t)()", "forbidden syntax"),
    ("[x for x in t]", "comprehensions"),
    ("sin(x=t)", "keyword arguments"),
    ("'abc'", "strings"),
    ("True", "booleans"),
    ("t and 1", "'and'/'or'"),
    ("1 if t else 2", "where(c, a, b)"),
    ("t % 2", "forbidden operator '%'"),
    ("not t", "forbidden operator 'not'"),
    ("t is t", "forbidden operator 'is'"),
    ("1j", "complex numbers"),
    ("sin(t, t)", "takes 1 argument"),
    ("max(t)", "at least 2"),
    ("where(t, 1)", "takes 3"),
    ("spinup(4, 0)", "T > 0"),
    ("spinup(4, -1)", "T > 0"),
    ("ramp(1, 0)", "T > 0"),
    ("sin", "is a function"),
    ("t(2)", "not a function"),
    ("1e999", "finite"),
    ("", "empty expression"),
    ("t +", "invalid expression"),
    ("(x := t)", "forbidden syntax"),
    ("f'{t}'", "f-strings"),
    ("t\x00", "invalid expression"),
]


@pytest.mark.parametrize("text, fragment", FORBIDDEN)
def test_forbidden_inputs_raise_input_error(text, fragment):
    with pytest.raises(InputError) as info:
        parse(text, "scene.toml: frames.hub.hinge.rate")
    assert str(info.value).startswith("scene.toml: frames.hub.hinge.rate: ")
    assert fragment in info.value.reason
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("value", [True, None, [1, 2], float("nan"), float("inf"), 10**400])
def test_non_numbers_and_non_finite_numbers_raise(value):
    with pytest.raises(InputError):
        parse(value, "x")


def test_malicious_expressions_are_not_executed():
    marker = Path(f"/tmp/PWNED_{uuid.uuid4().hex}")
    attacks = [
        f"__import__('os').system('touch {marker}')",
        "().__class__.__bases__[0].__subclasses__()[0]"
        f".__init__.__globals__['sys'].modules['os'].system('touch {marker}')",
        f"[c for c in ().__class__.__base__.__subclasses__()][0]('touch {marker}')",
        f"eval(\"__import__('os').system('touch {marker}')\")",
    ]
    for attack in attacks:
        with pytest.raises(InputError):
            parse(attack, "x")
    assert not marker.exists()


@pytest.mark.parametrize("text", [
    "(" * 5000 + "t" + ")" * 5000,
    "t" + "+t" * 500_000,
    "-" * 9999 + "t",
    "t**" * 3000 + "t",
    "sin(" * 150 + "t" + ")" * 150,
    "+".join(["t"] * 4000),
])
def test_huge_or_deep_input_is_refused_quickly(text):
    start = time.perf_counter()
    with pytest.raises(InputError):
        parse(text, "x")
    assert time.perf_counter() - start < 1.0


def test_moderate_nesting_is_accepted():
    e = parse("sin(" * 50 + "t" + ")" * 50, "x")
    assert np.isfinite(e.derivatives(np.array([0.3]))[2]).all()
    assert parse("-" * 500 + "t", "x").value(2.0) == 2.0
    assert parse("+".join(["t"] * 300), "x").derivatives(1.0)[1] == 300.0


EXPRESSION_ALPHABET = "t0123456789.+-*/()<>=!, eEpisnxqrtlogabmwhdupcT_[]'\"\\:"


@settings(max_examples=300, deadline=None, database=None)
@given(st.one_of(st.text(alphabet=EXPRESSION_ALPHABET, max_size=40), st.text(max_size=40)))
def test_random_strings_parse_or_raise_input_error(text):
    try:
        e = parse(text, "x")
    except InputError as err:
        assert "\n" not in str(err)
        return
    for array in e.derivatives(np.array([0.0, 0.5, 2.0])):
        assert array.shape == (3,)


def test_value_at_one_point_is_the_jets_value():
    """``Expr.state_value``/``value`` at one point (the nodes' scalar path) equal the jets'
    values bit for bit, NaN where the jets give NaN, over random points of every construct
    (division by zero, logs of negatives, switches, chained comparisons)."""
    rng = np.random.default_rng(7)
    texts = ["-400*(theta - ramp(0.5, 20)) - 900*theta_dot", "sin(theta)*theta_dot**2 + t",
             "exp(-theta_dot*t)*theta**3", "where(t < 1, 1/(1 - t), 0)", "1/(1-t)",
             "sqrt(t - 1) + abs(theta)", "max(theta, theta_dot, t) - min(theta, 2)",
             "spinup(4, 15) * theta", "log(t)", "t**theta", "(0 < t < 1) * theta",
             "tan(theta) / theta_dot", "-theta**0.5", "exp(800*t)", "cos(t)**-2"]
    for text in texts:
        e = parse(text, "x", state=True)
        for t, th, thd in rng.uniform(-3, 3, (100, 3)):
            with np.errstate(all="ignore"):
                ref = e.partials(np.array([t]), np.array([th]), np.array([thd]))[0][0]
            value = float(e.state_value(t, th, thd))
            assert value == ref or (np.isnan(value) and np.isnan(ref)), (text, t, th, thd)
    plain = parse("spinup(4, 15) + 0.1*sin(2*pi*t/40)", "x")
    for t in rng.uniform(0, 30, 50):
        assert float(plain.value(t)) == float(plain.value(np.array([t]))[0])
