"""Bad input through the command line: one line naming file, key and reason; exit 2;
no output files; expressions never execute."""

import uuid
from pathlib import Path

import pytest

from conftest import beam_scene, run_cli, write_scene

GOOD = beam_scene(nx=4, rate="spinup(4, 15)")

CASES = {
    "toml syntax": ("name = \n", "scene.toml", "TOML"),
    "unknown key": (GOOD.replace("length = 1.0", "lenght = 1.0"), "lenght", "did you mean"),
    "missing key": (GOOD.replace('material = "m"', ""), "material", "missing"),
    "wrong type": (GOOD.replace("thickness = 0.01", 'thickness = "thin"'), "thickness", "number"),
    "non-finite": (GOOD.replace("t_end = 1.0", "t_end = inf"), "t_end", "finite"),
    "non-positive length": (GOOD.replace("length = 1.0", "length = -1.0"), "length", "in (0, 10000]"),
    "zero E": (GOOD.replace("E = 200000000000.0", "E = 0.0"), "E", "in (0, 1e+18]"),
    "zero rho": (GOOD.replace("rho = 7800.0", "rho = 0.0"), "rho", "in (0, 1e+12]"),
    "nu out of range": (GOOD.replace("nu = 0.3", "nu = 0.5"), "nu", "0.5"),
    "unknown material": (GOOD.replace('material = "m"', 'material = "mm"'), "material", "unknown"),
    "unknown frame": (GOOD.replace('frame = "hub"', 'frame = "hubb"'), "frame", "unknown"),
    "monitor outside": (GOOD.replace("tip = [1.0, 0, 0]", "tip = [1.5, 0, 0]"), "monitors", "outside"),
    "zero hinge axis": (GOOD.replace("axis = [0, 0, 1]", "axis = [0, 0, 0]"), "axis", "zero"),
    "unknown name": (GOOD.replace("spinup(4, 15)", "spinup(4, 15) + foo"), "rate", "foo"),
    "attribute access": (GOOD.replace("spinup(4, 15)", "t.real"), "rate", "attribute"),
    "lambda": (GOOD.replace("spinup(4, 15)", "(lambda x: x)(t)"), "rate", "lambda"),
    "comprehension": (GOOD.replace("spinup(4, 15)", "sum([t for t in [1]])"), "rate", ""),
}


def _assert_clean_failure(result, tmp_path, key, fragment, before):
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert "scene.toml" in lines[0] and key in lines[0]
    assert fragment.lower() in lines[0].lower()
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scene_exits_2_with_one_line_and_writes_nothing(case, tmp_path, cache_env):
    text, key, fragment = CASES[case]
    path = write_scene(tmp_path, text)
    before = sorted(p.name for p in tmp_path.iterdir())
    result = run_cli(["run", path, "--out", tmp_path / "out"], cache_env, cwd=tmp_path)
    _assert_clean_failure(result, tmp_path, key, fragment, before)


def test_frame_cycle(tmp_path, cache_env):
    text = GOOD.replace("[frames.hub]", '[frames.a]\nparent = "hub"\n[frames.hub]\nparent = "a"')
    path = write_scene(tmp_path, text)
    before = sorted(p.name for p in tmp_path.iterdir())
    result = run_cli(["modes", path], cache_env, cwd=tmp_path)
    _assert_clean_failure(result, tmp_path, "frames", "cycle", before)


def test_missing_file(tmp_path, cache_env):
    result = run_cli(["run", tmp_path / "scene.toml"], cache_env, cwd=tmp_path)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "scene.toml" in result.stderr


@pytest.mark.parametrize("payload", [
    "__import__('os').system('touch {marker}')",
    "().__class__.__base__.__subclasses__()",
    "open('{marker}', 'w')",
    "exec(\"open('{marker}', 'w')\")",
])
def test_expressions_never_execute(payload, tmp_path, cache_env):
    marker = tmp_path / f"pwned-{uuid.uuid4().hex}"
    text = GOOD.replace('"spinup(4, 15)"', repr(payload.format(marker=marker)).replace("'", '"', 0))
    text = GOOD.replace("spinup(4, 15)", payload.format(marker=marker).replace('"', "'"))
    path = write_scene(tmp_path, text)
    result = run_cli(["run", path, "--out", tmp_path / "out"], cache_env, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "rate" in result.stderr and "Traceback" not in result.stderr
    assert not marker.exists()
    assert not (tmp_path / "out").exists()


def test_bad_command_line_values(tmp_path, cache_env):
    path = write_scene(tmp_path, GOOD)
    for args in (["run", path, "--dt", "-1"], ["run", path, "--n", "0"],
                 ["campbell", path, "--panel", "nope", "--axis", "0,0,1", "--speeds", "0:1:2"],
                 ["campbell", path, "--panel", "beam", "--axis", "0,0", "--speeds", "0:1:2"],
                 ["campbell", path, "--panel", "beam", "--axis", "0,0,1", "--speeds", "0:1"]):
        result = run_cli(args, cache_env, cwd=tmp_path)
        assert result.returncode == 2, (args, result.stderr)
        assert "Traceback" not in result.stderr


def test_unwritable_output_directory_is_reported_before_work(tmp_path, cache_env):
    import os
    path = write_scene(tmp_path, GOOD)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permission bits
            target = Path("/proc/flexdyn-cannot-write")
        else:
            target = locked / "out"
        result = run_cli(["run", path, "--out", target], cache_env, cwd=tmp_path)
    finally:
        locked.chmod(0o700)
    assert result.returncode == 2, result.stderr
    assert "cannot be written" in result.stderr and len(result.stderr.strip().splitlines()) == 1
