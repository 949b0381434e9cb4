import atexit
import gc
import os
import shutil
import tempfile

# The suite is compile-bound (~10 s a program on this CPU, the runs themselves short). Two XLA
# CPU flags make compiling cheaper; they change how fast the programs run, not what they
# compute (to rounding), measured on the whole suite on 2 cores (the per-file report below):
# - backend optimisation off: 14 % faster (compiling 23 % faster, running 18 % slower,
#   against --xla_backend_optimization_level=3, XLA's default);
# - on top of it, the older loop emitters instead of the fusion emitters: 1051 s -> 688 s,
#   compiling 1382 -> 778 worker-s (a period map's program compiles in half the time).
# Set before JAX starts its backend; subprocesses inherit them. A flag already in XLA_FLAGS
# is kept. Users' programs keep XLA's defaults.
for _flag, _value in (("--xla_backend_optimization_level", "0"),
                      ("--xla_cpu_use_fusion_emitters", "false")):
    if _flag not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_flag}={_value}").strip()

import jax  # noqa: E402
import pytest  # noqa: E402

# Tests validate in float64 (SPEC 2); library code never touches jax.config.
jax.config.update("jax_enable_x64", True)

# The suite's cost is compiling (~10 s a program on this CPU): the test workers share JAX's
# persistent compilation cache, so a program one worker compiled (or compiled before dropping
# it, below) is loaded, not compiled again. The controller makes the folder before it starts
# the workers, which inherit its environment; it is removed at the end of the session.
# (Only programs without host callbacks are cached: see `_simulate.plain_run`.)
if "RSJ_TEST_COMPILATION_CACHE" not in os.environ:
    os.environ["RSJ_TEST_COMPILATION_CACHE"] = tempfile.mkdtemp(prefix="rsj-jax-cache-")
    atexit.register(shutil.rmtree, os.environ["RSJ_TEST_COMPILATION_CACHE"], True)
jax.config.update("jax_compilation_cache_dir", os.environ["RSJ_TEST_COMPILATION_CACHE"])
# The tests' subprocesses (the command line, the examples) share the suite's cache.
os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ["RSJ_TEST_COMPILATION_CACHE"]
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

try:  # property-test profiles (tests/test_properties.py): `ci` by default, `nightly` larger.
    from hypothesis import HealthCheck, settings

    settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.register_profile("nightly", max_examples=5000, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.load_profile("ci")
except ImportError:  # the property tests skip themselves
    pass


# Every compiled XLA:CPU program keeps its code in memory mappings of its own (about a thousand
# for a period map), and the kernel allows a process 65530 (vm.max_map_count). A test worker
# that compiles a few hundred programs runs out, and XLA aborts in the middle of a compile. So a
# worker drops its compiled programs once it holds half that many mappings.
_MAP_BUDGET = 32_000


def _mappings():
    try:
        with open("/proc/self/maps") as maps:
            return sum(1 for _ in maps)
    except OSError:  # not Linux: no such limit to mind
        return 0


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    yield
    if _mappings() > _MAP_BUDGET:
        jax.clear_caches()
        gc.collect()


# Where the suite's time goes: each test's report carries the seconds JAX spent lowering and
# compiling programs in it (XLA's backend compile, a persistent-cache load included), and the
# controller prints them per file beside the wall time, after --durations' table.
_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_seconds = [0.0]


def _count_compile_time(event, duration_secs, **kwargs):
    if event in _COMPILE_EVENTS:
        _compile_seconds[0] += duration_secs


jax.monitoring.register_event_duration_secs_listener(_count_compile_time)


def _record_compile_time(item, phase):
    start = _compile_seconds[0]
    yield
    item.user_properties.append((f"compile_s_{phase}", _compile_seconds[0] - start))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    yield from _record_compile_time(item, "setup")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    yield from _record_compile_time(item, "call")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item):
    yield from _record_compile_time(item, "teardown")


_time_per_file = {}  # file: [wall s, compile s], on the controller (xdist sends the reports)


def pytest_runtest_logreport(report):
    wall_compile = _time_per_file.setdefault(report.nodeid.split("::")[0], [0.0, 0.0])
    wall_compile[0] += report.duration
    wall_compile[1] += dict(report.user_properties).get(f"compile_s_{report.when}", 0.0)


def pytest_terminal_summary(terminalreporter):
    if not _time_per_file:
        return
    rows = sorted(_time_per_file.items(), key=lambda kv: -kv[1][0])
    total = [sum(v[i] for _, v in rows) for i in (0, 1)]
    terminalreporter.section("time per file (worker-seconds; compile = lowering + XLA)")
    for name, (wall, comp) in rows + [("total", total)]:
        terminalreporter.write_line(f"{wall:8.1f} s  compile {comp:7.1f} s  {name}")
