import jax

# Tests validate in float64 (SPEC 2); library code never touches jax.config.
jax.config.update("jax_enable_x64", True)

try:  # property-test profiles (tests/test_properties.py): `ci` by default, `nightly` larger.
    from hypothesis import HealthCheck, settings

    settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.register_profile("nightly", max_examples=5000, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.load_profile("ci")
except ImportError:  # the property tests skip themselves
    pass
