"""Fuzzing (hypothesis, bounded budget): the expression parser, the scene loader and the
command line must either accept their input or refuse it as InputError / exit 2 with one
line naming the file -- never another exception, a traceback or a hang; absurd sizes are
refused up front."""

from __future__ import annotations

import datetime
import math
import os
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from conftest import DEMOS, run_cli
from flexdyn.input import expr
from flexdyn.errors import InputError
from flexdyn.input.scene import Scene, load_scene

BEAM = DEMOS / "spinup_beam" / "scene.toml"
T = np.array([0.0, 1e-9, 0.5, 1.0, 7.5, 15.0, 1e3, -1.0])

FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


# --- (a) the expression parser ----------------------------------------------------------

ALLOWED_LEAVES = ["t", "pi", "e", "0", "1", "2.5", "1e-3", "1e308", "0.0", "15"]
FORBIDDEN_LEAVES = ["x", "__import__", "True", "None", "'s'", "b'x'", "1j", "...",
                    "os", "sum", "[1]", "(1, 2)", "{1}", "{1: 2}", "f'{t}'", "1e999",
                    "9" * 5000]
UNARY = ["sin", "cos", "tan", "exp", "log", "sqrt", "abs"]
BINARY_OPS = ["+", "-", "*", "/", "**", "<", "<=", ">", ">=", "==", "!="]
FORBIDDEN_OPS = ["%", "//", "@", "&", "|", "^", "<<", ">>", " and ", " or ", " is ",
                 " in ", " not in ", " is not "]


def _ast_strings(allow_forbidden: bool):
    leaves = ALLOWED_LEAVES + (FORBIDDEN_LEAVES if allow_forbidden else [])
    ops = BINARY_OPS + (FORBIDDEN_OPS if allow_forbidden else [])

    def extend(children):
        pieces = [
            st.tuples(children, st.sampled_from(ops), children).map(
                lambda x: f"({x[0]}{x[1]}{x[2]})"),
            st.tuples(st.sampled_from(["-", "+"] + (["not ", "~"] if allow_forbidden else [])),
                      children).map(lambda x: f"{x[0]}{x[1]}"),
            st.tuples(st.sampled_from(UNARY), children).map(lambda x: f"{x[0]}({x[1]})"),
            st.tuples(st.sampled_from(["min", "max"]), st.lists(children, min_size=2,
                                                               max_size=4)).map(
                lambda x: f"{x[0]}({', '.join(x[1])})"),
            st.tuples(children, children, children).map(lambda x: f"where({x[0]}, {x[1]}, {x[2]})"),
            st.tuples(st.sampled_from(["spinup", "ramp"]), children, children).map(
                lambda x: f"{x[0]}({x[1]}, {x[2]})"),
        ]
        if allow_forbidden:
            pieces += [
                children.map(lambda c: f"{c}.real"),
                children.map(lambda c: f"{c}[0]"),
                children.map(lambda c: f"(lambda t: {c})(1)"),
                children.map(lambda c: f"[{c} for t in (1,)]"),
                st.tuples(children, children).map(lambda x: f"({x[0]} if t else {x[1]})"),
                children.map(lambda c: f"sin({c}, {c})"),           # wrong arity
                children.map(lambda c: f"sin(x={c})"),              # keyword
                children.map(lambda c: f"sin(*{c})"),               # starred
                children.map(lambda c: f"(y := {c})"),
                children.map(lambda c: f"({c})({c})"),              # call of a non-name
                children.map(lambda c: f"exec({c})"),
                children.map(lambda c: f"t({c})"),
                children.map(lambda c: f"spinup({c}, 0)"),          # period must be > 0
            ]
        return st.one_of(pieces)

    return st.recursive(st.sampled_from(leaves), extend, max_leaves=12)


TOKENS = st.sampled_from(ALLOWED_LEAVES + FORBIDDEN_LEAVES[:12] + BINARY_OPS + FORBIDDEN_OPS
                         + UNARY + ["min", "max", "where", "spinup", "ramp", "(", ")", ",",
                                    " ", "\n", "\t", "#", "\\", "\x00", "é", "\u2028", ":",
                                    ";", "=", "lambda", "import", "\"", "'", "[", "]"])


def _check_expression(source) -> None:
    """parse() either returns an Expr that evaluates (float arrays, no exception) or
    raises InputError with a one-line reason; nothing else, and quickly."""
    start = time.perf_counter()
    try:
        parsed = expr.parse(source, "fuzz.toml: frames.hub.hinge.rate")
    except InputError as err:
        assert err.where == "fuzz.toml: frames.hub.hinge.rate"
        assert "\n" not in str(err) and err.reason
    else:
        for t in (T, np.float64(2.0), np.linspace(0, 20, 7).reshape(7, 1)):
            f, d1, d2 = parsed.derivatives(t)
            for x in (f, d1, d2):
                assert x.dtype == np.float64 and x.shape == np.shape(t)
        parsed.value(T)
        parsed.is_constant()
        parsed.is_identically_zero(0.0, 1.0)
    assert time.perf_counter() - start < 2.0, "parser took too long"


@FAST
@given(_ast_strings(allow_forbidden=False))
def test_fuzz_expression_allowed_grammar_parses(source):
    # every tree built from allowed pieces alone is accepted, unless it is too deep
    # or folds to a constant period <= 0 / non-finite number
    try:
        parsed = expr.parse(source, "fuzz.toml: rate")
    except InputError as err:
        assert ("nested deeper" in err.reason or "needs a finite T > 0" in err.reason
                or "finite" in err.reason), (source, err.reason)
        return
    f, d1, d2 = parsed.derivatives(T)
    assert f.shape == d1.shape == d2.shape == T.shape


@FAST
@given(_ast_strings(allow_forbidden=True))
def test_fuzz_expression_random_asts(source):
    _check_expression(source)


@FAST
@given(st.lists(TOKENS, max_size=40).map("".join))
def test_fuzz_expression_token_soup(source):
    _check_expression(source)


@FAST
@given(st.one_of(st.text(max_size=200), st.integers(), st.floats(allow_nan=True),
                 st.booleans(), st.none(), st.lists(st.integers(), max_size=3),
                 st.binary(max_size=10)))
def test_fuzz_expression_any_value(source):
    _check_expression(source)


@pytest.mark.parametrize("source", [
    "-" * 5000 + "t", "(" * 200 + "t" + ")" * 200, "t" + "**t" * 300, "+".join(["t"] * 3000),
    "9**9**9**9**9", "exp(exp(exp(1000)))", "1" * 4400, "1" * 10_000, "sin(" * 99 + "t" + ")" * 99,
    "where(t, " * 60 + "t" + ", 1)" * 60, "t" * 10_001,
])
def test_expression_pathological_inputs(source):
    _check_expression(source)


# --- (b) the scene loader ---------------------------------------------------------------


def _toml_key(name: str) -> str:
    if name and all(c.isalnum() and c.isascii() or c in "_-" for c in name):
        return name
    return _toml_string(name)


def _toml_string(text: str) -> str:
    out = []
    for c in text:
        if c == '"':
            out.append('\\"')
        elif c == "\\":
            out.append("\\\\")
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def toml_value(value) -> str:
    """A TOML rendering of a value (inline tables for nested tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (datetime.datetime, datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def to_toml(data: dict) -> str:
    return "".join(f"{_toml_key(k)} = {toml_value(v)}\n" for k, v in data.items())


BASE = tomllib.loads(BEAM.read_text())
EXPR_PATHS = [("frames", "hub", "hinge", "rate")]


def _paths(node, prefix=()):
    """Every key path in the tree (tables and leaves)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _tables(node, prefix=()):
    if isinstance(node, dict):
        yield prefix
        for k, v in node.items():
            yield from _tables(v, prefix + (k,))


def _get(data, path):
    for p in path:
        data = data[p]
    return data


NUMBERS = st.one_of(
    st.sampled_from([0, -1, 1, -0.0, 0.5, 1e308, -1e308, 1e-308, 5e-324, 2**63 - 1, -2**63,
                     math.nan, math.inf, -math.inf, 1e-300, 1e300, 3, 10**6]),
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**63, 2**63 - 1))
SCALARS = st.one_of(NUMBERS, st.booleans(), st.text(max_size=30),
                    st.datetimes(max_value=datetime.datetime(9999, 1, 1)).map(
                        lambda d: d.replace(microsecond=0)),
                    st.dates(), st.sampled_from(["", "hub", "ground", "beam_material",
                                                 "spinup(4, 15)", "t.real", "nan", "inf"]))
VALUES = st.recursive(SCALARS, lambda c: st.one_of(
    st.lists(c, max_size=4), st.dictionaries(st.text(max_size=8), c, max_size=3)), max_leaves=8)
EXPRESSIONS = st.one_of(_ast_strings(allow_forbidden=True), st.text(max_size=50), NUMBERS)
KEY_NAMES = st.one_of(st.text(max_size=12), st.sampled_from(
    ["name", "t_end", "dt", "hinge", "omega", "velocity", "mesh", "nx", "parent", "ground",
     "rate", "angle", "monitors", "n_modes", "frame", "material"]))


@st.composite
def mutated_scenes(draw, values=VALUES, numbers=NUMBERS, max_ops=4):
    """The spin-up beam scene with 1..max_ops random mutations."""
    import copy

    data = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, max_ops))):
        kind = draw(st.sampled_from(["drop", "replace", "number", "expression", "add_key"]))
        paths = list(_paths(data))
        if kind == "drop" and paths:
            path = draw(st.sampled_from(paths))
            parent = _get(data, path[:-1])
            parent.pop(path[-1]) if isinstance(parent, dict) else parent.pop(path[-1])
        elif kind == "replace" and paths:
            path = draw(st.sampled_from(paths))
            _get(data, path[:-1])[path[-1]] = draw(values)
        elif kind == "number":
            leaves = [p for p in paths if isinstance(_get(data, p), (int, float))
                      and not isinstance(_get(data, p), bool)]
            if leaves:
                path = draw(st.sampled_from(leaves))
                _get(data, path[:-1])[path[-1]] = draw(numbers)
        elif kind == "expression":
            try:
                hinge = _get(data, ("frames", "hub", "hinge"))
            except (KeyError, TypeError, IndexError):
                continue
            if isinstance(hinge, dict):
                hinge[draw(st.sampled_from(["rate", "angle"]))] = draw(EXPRESSIONS)
        elif kind == "add_key":
            tables = list(_tables(data))
            path = draw(st.sampled_from(tables))
            _get(data, path)[draw(KEY_NAMES)] = draw(values)
    return data


def _check_load(path: Path):
    start = time.perf_counter()
    try:
        scene = load_scene(path)
    except InputError as err:
        text = str(err)
        assert "\n" not in text and "\r" not in text, text
        assert str(path) in text, text
        scene = None
    else:
        assert isinstance(scene, Scene)
    assert time.perf_counter() - start < 2.0
    return scene


@FAST
@given(mutated_scenes())
def test_fuzz_scene_loader(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "scene.toml"
    path.write_text(to_toml(data), encoding="utf-8")
    assert tomllib.loads(path.read_text()) == data or _has_nan(data)   # the writer is faithful
    _check_load(path)


def _has_nan(node) -> bool:
    if isinstance(node, float):
        return math.isnan(node)
    if isinstance(node, dict):
        return any(_has_nan(v) for v in node.values())
    if isinstance(node, list):
        return any(_has_nan(v) for v in node)
    return False


@FAST
@given(st.binary(max_size=300))
def test_fuzz_scene_loader_raw_bytes(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("fuzz") / "scene.toml"
    path.write_bytes(BEAM.read_bytes()[: len(blob)] + blob)
    _check_load(path)


def test_unmutated_base_round_trips(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(to_toml(BASE))
    assert isinstance(load_scene(path), Scene)


# --- (c) mutated scenes through the command line ------------------------------------------

# Values that keep a process short: the mutations refuse, or leave a scene that runs in
# seconds. Huge valid end times / tiny steps are left to the dedicated tests below
# (they are known failures), and huge valid meshes or mode counts would only be slow.
CLI_NUMBERS = st.sampled_from([0, -1, -0.0, math.nan, math.inf, -math.inf, 1e308, 2**63 - 1,
                               0.5, 3, "4", True])
CLI_VALUES = st.one_of(CLI_NUMBERS, st.text(max_size=10), st.just([]), st.just({}),
                       st.just([1, 2, 3]), st.just(datetime.date(2020, 1, 1)))


@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(mutated_scenes(values=CLI_VALUES, numbers=CLI_NUMBERS, max_ops=2))
def test_fuzz_cli_exit_0_or_2(tmp_path_factory, cache_env, data):
    directory = tmp_path_factory.mktemp("cli")
    path = directory / "scene.toml"
    path.write_text(to_toml(data), encoding="utf-8")
    scene = _check_load(path)
    if scene is not None:       # keep a valid run short (the time keys are not fuzzed here)
        assume(scene.t_end <= 60 and (scene.dt is None or scene.dt >= 1e-4)
               and all(p.n_modes <= 20 and p.mesh.nx * p.mesh.ny * p.mesh.layers <= 200
                       for p in scene.panels.values()))
    result = run_cli(["run", path, "--out", directory / "out", "--no-plots", "--t-end", "1"],
                     cache_env, cwd=directory, timeout=120)
    assert "Traceback" not in result.stderr, result.stderr
    assert result.returncode in (0, 2), (result.returncode, result.stderr)
    if result.returncode == 2:
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "scene.toml" in lines[0], result.stderr
        assert not (directory / "out").exists()


# --- (d) absurd sizes, refused up front ---------------------------------------------------

GOOD = BEAM.read_text()


def _refused_quickly(tmp_path, cache_env, text, key, strict=True):
    """Exit 2 with one line naming the file and key, in a few seconds, nothing written.

    ``strict=False``: the refusal may come after the offline stage (the step count of the
    default step needs the modes), so the operator cache may be filled and the run
    directory may exist -- but empty."""
    path = tmp_path / "scene.toml"
    path.write_text(text)
    before = sorted(p.name for p in tmp_path.iterdir())
    caches = [Path(cache_env[k]) for k in ("FLEXDYN_MESH_DIR", "FLEXDYN_CACHE_DIR")]
    cached = [sorted(os.listdir(c)) if c.exists() else [] for c in caches]
    start = time.perf_counter()
    result = run_cli(["run", path, "--out", tmp_path / "out"], cache_env, cwd=tmp_path,
                     timeout=60)
    elapsed = time.perf_counter() - start
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "scene.toml" in lines[0] and key in lines[0], result.stderr
    assert len(lines[0]) < 500
    assert elapsed < 5.0, elapsed
    if strict:
        assert sorted(p.name for p in tmp_path.iterdir()) == before      # no file written
        assert [sorted(os.listdir(c)) if c.exists() else [] for c in caches] == cached
    else:
        assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_one_megabyte_expression_refused(tmp_path, cache_env):
    big = "t+" * (500_000) + "t"
    _refused_quickly(tmp_path, cache_env, GOOD.replace('"spinup(4, 15)"', f'"{big}"'), "rate")


def test_billion_cell_mesh_refused(tmp_path, cache_env):
    text = GOOD.replace("mesh = {nx = 20, ny = 1, layers = 1, order = 2}",
                        "mesh = {nx = 1000, ny = 1000, layers = 1000, order = 2}")
    _refused_quickly(tmp_path, cache_env, text, "mesh")



def test_absurd_step_count_with_explicit_dt_refused(tmp_path, cache_env):
    assert "t_end = 30.0" in GOOD
    _refused_quickly(tmp_path, cache_env, GOOD.replace("t_end = 30.0", "t_end = 30.0\ndt = 1e-300"),
                     "dt")


def test_absurd_step_count_with_default_dt_refused(tmp_path, cache_env):
    _refused_quickly(tmp_path, cache_env, GOOD.replace("t_end = 30.0", "t_end = 1e12"), "t_end",
                     strict=False)


def test_tiny_end_time_runs_or_refuses(tmp_path, cache_env):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD.replace("t_end = 30.0", "t_end = 1e-300"))
    result = run_cli(["run", path, "--out", tmp_path / "out", "--no-plots"], cache_env,
                     cwd=tmp_path, timeout=120)
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    assert result.returncode in (0, 2), result.stderr


def test_absurd_mode_count_refused(tmp_path, cache_env):
    text = GOOD.replace("n_modes = 8", "n_modes = 100000")
    _refused_quickly(tmp_path, cache_env, text, "n_modes")
