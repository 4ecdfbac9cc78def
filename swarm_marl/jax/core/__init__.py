"""Pure JAX kernels of one swarm: arrays of shape ``(N, d)`` (vmap adds the batch axis).

Each module mirrors the numpy module of the same name in :mod:`swarm_marl.core`, which is the
reference: the same formulas in the same order, in float32, with masks instead of ragged
lists and no Python control flow on traced values (docs/theory.md gives the math; the
equivalence tests in ``tests/test_jax_env.py`` hold every kernel against the numpy engine).
"""
