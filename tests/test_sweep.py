"""Batched sweeps: values, resume after SIGKILL, sharding over 4 host devices."""

import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax._applications import sweep as _sweep

xr = pytest.importorskip("xarray")

# Shared by the test process and the worker subprocesses.
SETUP = """
import jax
jax.config.update("jax_enable_x64", True)
import robosperm_jax as rsj
# The sweep machinery (chunks, resume, sharding, processes) on the transient reference; the
# periodic-orbit engine's continuation has its own test below.
CFG = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                    n_transient=2, steady_state=rsj.Transient())
FIELDS = {"planar": rsj.PlanarField(), "helical": rsj.HelicalField()}
GRID = {"viscosity": [1.0, 5.0], "frequency": [0.5, 1.0, 2.0]}
def run(path=None, callback=None):
    return rsj.sweep(rsj.Robot(), rsj.Fluid(), FIELDS, CFG, grid=GRID, chunk=2, path=path,
                     callback=callback, diagnostics=("mean_speed", "wave_amplitude"))
"""
ns = {}
exec(SETUP, ns)

# A sweep's point and its single run are the same Transient integration (no iterative solve)
# compiled batched and alone: they differ by rounding, which the scheme amplifies over its
# periods by an amount measured, not assumed: the same comparison in float32 differs by
# 7e-5 (planar; helical 5e-5), so float64 by ~1e-13 (helpers.rounding_tolerance: 1.3e-12).
# The sweeps here differ from their single runs by <= 2.7e-13 (AVX2 5.7e-13); 1e-10 keeps a
# margin for longer transients and other CPUs, far below a physical difference.
ROUNDING_RTOL = 1e-10


def _single_config(n_transient):
    """CFG for the single run of a sweep's point: its transient, without error control."""
    return dataclasses.replace(ns["CFG"], n_transient=n_transient, accuracy=None)


def _worker(code, tmp_path, env=None):
    script = tmp_path / "worker.py"
    script.write_text(SETUP + textwrap.dedent(code))
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=600)


@pytest.fixture(scope="module")
def reference():
    return ns["run"]()


def test_sweep_values_dims_and_metadata(reference):
    ds = reference
    assert ds.mean_speed.dims == ("mode", "viscosity", "frequency")
    assert list(ds.mode.values) == ["planar", "helical"]
    assert ds.mean_speed.attrs["units"] == "m/s" and ds.viscosity.attrs["units"] == "Pa s"
    assert "config" in ds.attrs and int(ds.done.min()) == 1
    assert ds.status.attrs["flag_meanings"].split() == [s.name for s in rsj.Status]
    # This deliberately short transient leaves some points outside the model (the start-up's
    # tail slope): both kinds of point are checked against their own single run.
    assert {0, int(rsj.Status.large_slope)} <= set(np.unique(ds.status.values).tolist())
    for mode, field in ns["FIELDS"].items():
        for mu in (1.0, 5.0):
            for freq in (1.0, 2.0):
                point = ds.sel(mode=mode, viscosity=mu, frequency=freq)
                single = rsj.simulate(rsj.Robot(), rsj.Fluid(viscosity=mu),
                                      type(field)(frequency=freq),
                                      _single_config(int(point.n_transient)), throw=False)
                assert int(point.status) == int(single.status)
                if int(single.status) == rsj.Status.ok:
                    # ROUNDING_RTOL: measured <= 1.5e-13 (AVX2 1.2e-13).
                    np.testing.assert_allclose(float(point.mean_speed),
                                               float(single.mean_speed), rtol=ROUNDING_RTOL)
                    assert np.isnan(float(point.failure_time))
                else:  # masked: NaN, with the time of the failure kept
                    assert np.isnan(float(point.mean_speed))
                    assert np.isnan(float(point.wave_amplitude))
                    assert float(point.failure_time) == float(single.failure_time)


def test_sweep_keeps_outside_model_values_when_asked(monkeypatch):
    def kept_sweep():
        return rsj.sweep(rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.PlanarField(), ns["CFG"],
                         grid={"frequency": [1.0]}, mask_failures=False)

    kept = kept_sweep()
    assert int(kept.status[0]) == rsj.Status.large_slope
    # The single run's own speed (a `Result`'s, not masked: the status is large_slope).
    single = rsj.simulate(rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.PlanarField(frequency=1.0),
                          _single_config(int(kept.n_transient[0])), throw=False)
    # ROUNDING_RTOL: measured 9.7e-14 (AVX2 7.7e-14).
    np.testing.assert_allclose(float(kept.mean_speed[0]), float(single.mean_speed),
                               rtol=ROUNDING_RTOL)
    # The same sweep again (equal, freshly built arguments) reuses the compiled program:
    # nothing is traced (the sweep's batched program calls `plain_run` only when traced).
    traced = []
    run = _sweep.plain_run
    monkeypatch.setattr(_sweep, "plain_run", lambda *a, **k: traced.append(1) or run(*a, **k))
    again = kept_sweep()
    assert not traced
    np.testing.assert_array_equal(again.mean_speed.values, kept.mean_speed.values)


@pytest.mark.nightly
def test_sweep_killed_midway_resumes_to_the_same_numbers_bit_for_bit(reference, tmp_path):
    path = tmp_path / "sweep.nc"
    killed = _worker(f"""
import os, signal
calls = []
def die(done, total):
    calls.append(done)
    if len(calls) == 3:  # after two chunks were written
        os.kill(os.getpid(), signal.SIGKILL)
run(path={str(path)!r}, callback=die)
""", tmp_path)
    assert killed.returncode == -9, killed.stderr
    partial = xr.open_dataset(path, engine="scipy")
    n_done = int(partial.done.sum())
    partial.close()
    assert 0 < n_done < 12
    seen = []
    resumed = ns["run"](path=path, callback=lambda d, t: seen.append(d))
    assert seen[0] == n_done  # the saved points were not recomputed
    for name in ("mean_speed", "wave_amplitude", "n_transient", "status", "failure_time"):
        assert np.array_equal(resumed[name].values, reference[name].values,
                              equal_nan=name not in ("n_transient", "status")), name
    on_disk = xr.open_dataset(path, engine="scipy")
    assert np.array_equal(on_disk.mean_speed.values, reference.mean_speed.values, equal_nan=True)
    on_disk.close()


@pytest.mark.nightly
def test_sweep_sharded_over_four_host_devices_matches_one_device(reference, tmp_path):
    out = tmp_path / "sharded.nc"
    proc = _worker(f"""
assert jax.device_count() == 4, jax.devices()
run(path={str(out)!r})
""", tmp_path, env={"XLA_FLAGS": "--xla_force_host_platform_device_count=4"})
    assert proc.returncode == 0, proc.stderr
    sharded = xr.open_dataset(out, engine="scipy")
    assert int(sharded.attrs["jax_devices"]) == 4
    # Not measured here (nightly): the points are batched differently on four devices, so
    # they may round apart as a sweep and its single runs do (ROUNDING_RTOL: those measured
    # up to 5.7e-13, which 1e-12 did not safely allow).
    np.testing.assert_allclose(sharded.mean_speed.values, reference.mean_speed.values,
                               rtol=ROUNDING_RTOL, atol=0)
    assert np.array_equal(sharded.status.values, reference.status.values)
    sharded.close()


def test_sweep_groups_points_by_the_transient_each_needs():
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                        steady_state=rsj.Transient())
    ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), cfg,
                   grid={"frequency": [0.5, 4.0]})
    assert ds.mean_speed.dims == ("frequency",)
    n = ds.n_transient.values
    assert n[0] < n[1]
    for f, ni, v in zip([0.5, 4.0], n, ds.mean_speed.values, strict=True):
        single, _ = rsj.mean_speed(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(frequency=f),
                                   dataclasses.replace(cfg, n_transient=int(ni), accuracy=None),
                                   throw=False)
        # ROUNDING_RTOL: measured 2.7e-13 (AVX2 5.7e-13, after 32 periods). Not NaN: a point
        # whose status is not ok would be NaN in both.
        np.testing.assert_allclose(v, float(single), rtol=ROUNDING_RTOL, equal_nan=False)


def test_bad_sweep_requests_raise():
    with pytest.raises(ValueError, match="cannot sweep"):
        rsj.sweep(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), grid={"colour": [1.0]})
    with pytest.raises(ValueError, match="unknown diagnostic"):
        rsj.sweep(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), grid={"frequency": [1.0]},
                  diagnostics=("speediness",))
    # Every point's values are checked before anything runs (the batched programs carry no
    # runtime check): a bad one is a ValueError naming the field and its value.
    with pytest.raises(ValueError, match=r"Fluid\.viscosity = -1\.0 is invalid"):
        rsj.sweep(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), grid={"viscosity": [1.0, -1.0]})
    with pytest.raises(ValueError, match=r"PlanarField\.frequency = nan is invalid"):
        rsj.evaluate_designs(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), None,
                             {"frequency": [1.0, float("nan")]})


@pytest.mark.nightly
def test_sweep_over_two_processes_under_jax_distributed_matches_one(reference, tmp_path):
    """Two processes on localhost (`jax.distributed`, CPU): chunks dealt between them, the
    results gathered to both and written once; the numbers equal the one-process sweep."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "multi.nc"
    start = f"""
import sys
import jax
pid = int(sys.argv[1])
jax.distributed.initialize(coordinator_address="127.0.0.1:{port}", num_processes=2,
                           process_id=pid)
"""
    code = f"""
ds = run(path={str(out)!r})
import numpy as np
np.save({str(tmp_path)!r} + f"/speeds{{pid}}.npy", ds.mean_speed.values)
jax.distributed.shutdown()
"""
    script = tmp_path / "multi.py"
    script.write_text(textwrap.dedent(start) + SETUP + textwrap.dedent(code))
    procs = [subprocess.Popen([sys.executable, str(script), str(i)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
    merged = xr.open_dataset(out, engine="scipy")
    for name in ("mean_speed", "wave_amplitude", "status", "n_transient"):
        assert np.array_equal(merged[name].values, reference[name].values, equal_nan=True), name
    merged.close()
    for i in range(2):  # each process returned the whole grid
        assert np.array_equal(np.load(tmp_path / f"speeds{i}.npy"), reference.mean_speed.values,
                              equal_nan=True)
    assert not list(tmp_path.glob("multi.nc.part*"))  # the part files were merged away


def test_orbit_sweep_continues_along_frequency_and_resumes_exactly(tmp_path):
    """With the periodic-orbit engine each frequency after the first starts from its
    predecessor's orbit (no warm-up): the values equal cold single runs to the solve's
    tolerance, and a sweep interrupted after its first chunk resumes to the same numbers."""
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16,
                        steady_state=rsj.PeriodicOrbit(tol=1e-11))
    grid = {"viscosity": [5.0], "frequency": [1.0, 2.0, 4.0]}
    fields = {"helical": rsj.HelicalField()}
    ref = rsj.sweep(rsj.Robot(), rsj.Fluid(), fields, cfg, grid=grid, chunk=2)
    assert np.all(ref.status.values == 0)
    # Continued points ran no warm-up (n_transient 0), the first of each line did.
    assert np.all(ref.n_transient.values[..., 1:] == 0) and np.all(ref.n_transient.values[..., 0])
    # Cold starts with one warm-up for all three, the longest the engine picks for them (8
    # periods; 4 at 1 and 2 Hz): one program to compile, and each converges to its orbit.
    cold_cfg = dataclasses.replace(cfg, n_transient=8)
    for m, field in fields.items():
        for j, f in enumerate(grid["frequency"]):
            cold = rsj.mean_speed(rsj.Robot(), rsj.Fluid(viscosity=5.0),
                                  type(field)(frequency=f), cold_cfg)
            # Both within tol A of the orbit (A <= 10 at these points, error_check), the speed
            # S_U ~ 2.4 times that: 2 x 1e-11 x 10 x 2.4 = 5e-10. Measured <= 2.3e-11 (AVX2 too).
            np.testing.assert_allclose(float(ref.mean_speed.sel(mode=m)[0, j]), float(cold),
                                       rtol=1e-8)
    path = tmp_path / "orbit.nc"

    def stop(done, total):
        if 0 < done < total:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        rsj.sweep(rsj.Robot(), rsj.Fluid(), fields, cfg, grid=grid, chunk=2, path=path,
                  callback=stop)
    resumed = rsj.sweep(rsj.Robot(), rsj.Fluid(), fields, cfg, grid=grid, chunk=2, path=path)
    assert np.array_equal(resumed.mean_speed.values, ref.mean_speed.values)


def test_error_controlled_sweep_controls_after_all_runs_and_resumes_exactly(tmp_path):
    """The error control of a sweep runs after all its points' runs, block by block of ok
    points: interrupted in its runs or in its control, a sweep resumes to the same numbers
    bit for bit, and its progress counts each point's run and control."""
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, accuracy=0.05,
                        steady_state=rsj.PeriodicOrbit(tol=1e-10))
    grid = {"viscosity": [1.0, 5.0], "frequency": [1.0, 2.0, 4.0]}
    args = (rsj.Robot(), rsj.Fluid(), rsj.HelicalField(), cfg)
    seen = []
    ref = rsj.sweep(*args, grid=grid, chunk=1, callback=lambda d, t: seen.append((d, t)))
    assert np.all(ref.status.values == 0) and np.all(np.isfinite(ref.speed_error.values))
    # 6 runs (a step each), then 2 blocks of the control (4 points, then 2): 12 steps in all.
    assert seen == [(0, 12), (1, 12), (2, 12), (3, 12), (4, 12), (5, 12), (6, 12), (10, 12),
                    (12, 12)]
    for stop_at in (3, 10):  # in the runs; in the control, after its first block
        path = tmp_path / f"controlled{stop_at}.nc"

        def stop(done, total, stop_at=stop_at):
            if done == stop_at:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            rsj.sweep(*args, grid=grid, chunk=1, path=path, callback=stop)
        again = []
        resumed = rsj.sweep(*args, grid=grid, chunk=1, path=path,
                            callback=lambda d, t, again=again: again.append(d))
        assert again[0] == stop_at  # the saved runs and control blocks were not redone
        for name in ("mean_speed", "speed_error", "n_nodes", "steps_per_cycle", "status"):
            assert np.array_equal(resumed[name].values, ref[name].values), (stop_at, name)


def test_batched_applications_settle_and_report_as_the_single_call_does():
    """sweep and evaluate_designs go through the one driver's batched form: a point the
    engine does not converge on (two solve periods) is settled by the long-transient fallback
    as `mean_speed` settles it, to the same number and status."""
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=2,
                        accuracy=None, steady_state=rsj.PeriodicOrbit(max_iterations=2))
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField(frequency=2.0)
    freqs = [2.0, 3.0]
    single = [rsj.mean_speed(robot, fluid, dataclasses.replace(field, frequency=f), cfg,
                             throw=False) for f in freqs]
    assert all(int(s) == rsj.Status.ok for _, s in single)
    ds = rsj.sweep(robot, fluid, field, cfg, grid={"frequency": freqs})
    values, _, status = rsj.evaluate_designs(robot, fluid, field, cfg,
                                             {"frequency": np.array(freqs)})
    for i, (u, s) in enumerate(single):
        assert int(ds["status"].values[i]) == int(status[i]) == int(s)
        np.testing.assert_allclose([float(ds["mean_speed"].values[i]), values[i]], float(u),
                                   rtol=1e-9)


def test_a_sweep_of_diagnostics_without_the_speed_stores_them():
    """Without error control nothing needs the mean speed: a sweep of the wavelength alone
    stores it, as `simulate` computes it at each point."""
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                        accuracy=None)
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    ds = rsj.sweep(robot, fluid, field, cfg, grid={"frequency": [1.0, 2.0]},
                   diagnostics=("wavelength",))
    assert "mean_speed" not in ds
    for i, f in enumerate([1.0, 2.0]):
        r = rsj.simulate(robot, fluid, dataclasses.replace(field, frequency=f), cfg)
        assert float(ds["wavelength"].values[i]) == pytest.approx(float(r.wavelength), rel=1e-9)
