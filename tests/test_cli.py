"""The `robosperm` command line: help, one-line errors with exit status 2, simulate, sweep."""

import json
import os
import subprocess
import sys

import pytest

from robosperm_jax.cli import main

TINY = ["--nodes", "12", "--steps-per-cycle", "64", "--cycles", "1", "--transient", "2"]


def robosperm(*args):
    return subprocess.run([sys.executable, "-m", "robosperm_jax.cli", *args],
                          capture_output=True, text=True, timeout=600)


def test_help_lists_every_command_and_flag_units():
    top = robosperm("--help")
    assert top.returncode == 0
    for cmd in ("simulate", "sweep", "map", "optimize", "calibrate", "reproduce"):
        assert cmd in top.stdout
    sim = robosperm("simulate", "--help")
    assert sim.returncode == 0
    for unit in ("um", "GPa", "Hz", "Pa s", "mT", "degrees"):
        assert unit in sim.stdout


@pytest.mark.parametrize("args", [
    ["simulate", "--viscosity", "-1"],
    ["simulate", "--frequency", "abc"],
    ["simulate", "--mode", "spiral"],
    ["simulate", "--hydrodynamics", "stokes"],
    ["sweep", "--frequency", "1:2"],
    ["sweep"],
    ["teleport"],
])
def test_bad_arguments_give_one_line_and_status_2(args, capsys):
    # In this process (the entry point's own process is the other tests'): no traceback means
    # no exception escapes `main`.
    try:
        code = main(args)
    except SystemExit as stop:
        code = stop.code
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0]


def test_simulate_prints_and_saves(tmp_path):
    r = robosperm("simulate", "--mode", "helical", *TINY, "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "mean_speed_um_s" in r.stdout
    summary = json.loads((tmp_path / "result.json").read_text())
    assert summary["mean_speed_um_s"] > 0 and summary["n_transient"] == 2
    assert (tmp_path / "trajectory.npz").exists()


def test_sweep_writes_netcdf(tmp_path):
    xr = pytest.importorskip("xarray")
    out = tmp_path / "grid.nc"
    r = robosperm("sweep", "--modes", "planar", "--frequency", "1,2", *TINY, "--out", str(out))
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(out, engine="scipy") as ds:
        assert ds.mean_speed.shape == (1, 1, 2)


def test_a_failed_simulation_exits_1_with_one_line_and_keeps_its_record(tmp_path):
    # A 20 MPa tail bends past the small-deflection range: status large_slope.
    r = robosperm("simulate", "--modulus", "0.02", *TINY, "--out", str(tmp_path))
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "outside_model" in lines[0] and "slope" in lines[0]
    assert "Traceback" not in r.stderr
    assert json.loads((tmp_path / "result.json").read_text())["status"] == "large_slope"


def _atimes(folder):
    """JAX's cache entries in `folder`: {key: last-access stamp} (`-atime` files)."""
    return {p.name: p.read_bytes() for p in folder.glob("*-atime")}


def test_a_second_run_loads_the_first_runs_compiled_programs(tmp_path):
    """With JAX's persistent compilation cache set as the Makefile sets it for its model
    targets, the first process writes the command's programs and the second loads every one
    it wrote (JAX stamps an entry's access time when it loads it; a recompiled program would
    leave its entry as it was) and prints the same numbers."""
    cache = tmp_path / "cache"
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
               JAX_COMPILATION_CACHE_MAX_SIZE=str(2**30))
    run = lambda *a: subprocess.run([sys.executable, "-m", "robosperm_jax.cli", *a],  # noqa: E731
                                    capture_output=True, text=True, timeout=600, env=env)
    args = ["simulate", *TINY]
    first = run(*args)
    assert first.returncode == 0, first.stderr
    written = _atimes(cache)
    assert written
    second = run(*args)
    assert second.returncode == 0, second.stderr
    loaded = _atimes(cache)
    assert loaded.keys() == written.keys()
    assert all(loaded[k] != written[k] for k in written)
    assert second.stdout == first.stdout
