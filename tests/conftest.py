import jax

# Tests validate in float64 (SPEC 2); library code never touches jax.config.
jax.config.update("jax_enable_x64", True)
