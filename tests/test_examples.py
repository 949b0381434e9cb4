"""The examples in examples/ (and `robosperm animate`) run at their quick setting and say
something that could be wrong: a finite speed, a recovered moment, a figure on disk."""

import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLES = sorted(p.stem for p in (ROOT / "examples").glob("*.py"))


def run(args, cwd):
    # The scripts share the test workers' compilation cache (conftest.py): the examples
    # that run the same programs compile them once.
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=os.environ["RSJ_TEST_COMPILATION_CACHE"],
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1")
    r = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd,
                       timeout=600, check=False, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def numbers(pattern, text):
    return np.array([float(x) for x in re.findall(pattern, text)])


CHECKS = {
    # Both modes swim head first at every frequency (positive, finite speeds), ok.
    "frequency_response": lambda out: (
        numbers(r"mean speed =\s*(\S+) um/s", out).size == 6
        and np.all(numbers(r"mean speed =\s*(\S+) um/s", out) > 0)
        and out.count("status = ok") == 6),
    # A few adam steps on ln U raise the speed.
    "design_gradient": lambda out: numbers(r"speed gain: (\S+)", out)[0] > 1.0,
    # Every grid point has a finite Sp and a positive dimensionless speed.
    "sperm_number_map": lambda out: (
        numbers(r"U / \(L f\) = (\S+)", out).size == 6
        and np.all(numbers(r"U / \(L f\) = (\S+)", out) > 0)
        and np.all(np.isfinite(numbers(r"Sp =\s*(\S+)", out)))),
    # The fit recovers the moment the synthetic CSV was simulated at.
    "calibrate_csv": lambda out: abs(numbers(r"known moment = (\S+)", out)[0]) < 1e-3,
    # The holder feels a finite thrust; the tip moves.
    "tethered_thrust": lambda out: (
        np.all(np.isfinite(numbers(r"mean thrust =\s*(\S+) nN", out)))
        and np.all(numbers(r"tip amplitude =\s*(\S+) um", out) > 0)),
    # The custom field drives the robot forward, as the built-in one does.
    "custom_field": lambda out: (np.all(numbers(r"mean speed =\s*(\S+) um/s", out) > 0)
                                 and out.count("status = ok") == 2),
}


def test_every_example_is_checked():
    assert set(EXAMPLES) == set(CHECKS), "add a check for each example in examples/"


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_runs_quick(name, tmp_path):
    out = run([str(ROOT / "examples" / f"{name}.py"), "--quick", "--out", str(tmp_path)],
              cwd=tmp_path)
    png = tmp_path / f"{name}.png"
    assert png.exists() and png.stat().st_size > 5_000, out
    assert CHECKS[name](out), out


def test_animate_writes_a_gif(tmp_path):
    gif = tmp_path / "swimmer.gif"
    out = run(["-m", "robosperm_jax.cli", "animate", "--quick", "--mode", "helical",
               "--tail-model", "small_deflection", "--out", str(gif)], cwd=ROOT)
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 9  # one period of 8 shapes, and its end
    assert "(ok)" in out
