"""3-vector helpers written as explicit component sums.

Inside the contact kernel, XLA's CPU backend turned ``jnp.sum(a * b, axis=-1)`` over the
trailing length-3 axis into separate YNNPACK reduction fusions (the top entries of a profile of
the 14,000-sphere bed); explicit component sums fuse into the elementwise loops. Measured with
``benchmarks/dem_layout.py``: the whole kernel is ~15 % faster (138 vs 160 ns per pair, CPU), although
a lone reduction is faster with ``jnp.sum``.
"""
import jax.numpy as jnp


def dot3(a, b):
    """a . b over the trailing length-3 axis: (..., 3), (..., 3) -> (...)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def cross3(a, b, xp=jnp):
    """a x b over the trailing length-3 axis: (..., 3), (..., 3) -> (..., 3), as stacked components.

    ``jnp.cross`` lowers to slices and concatenations that XLA's CPU backend kept in a fusion of
    their own in the contact kernel (83 of ~196 us per block of 256 pairs in a trace of ``medium``);
    the stacked components fuse with the surrounding arithmetic (``compute_forces`` -12 %, measured
    with ``benchmarks/force_kernel_parts.py``)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return xp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def norm3(a):
    """|a| over the trailing length-3 axis: (..., 3) -> (...)."""
    return jnp.sqrt(dot3(a, a))


def matvec3(m, v, xp=jnp):
    """m (..., 3, 3) @ v (..., 3) (``xp``: jax.numpy or numpy)."""
    return xp.stack([dot3(m[..., k, :], v) for k in range(3)], axis=-1)


def rmatvec3(m, v, xp=jnp):
    """m^T (..., 3, 3) @ v (..., 3) (``xp``: jax.numpy or numpy)."""
    return xp.stack([dot3(m[..., :, k], v) for k in range(3)], axis=-1)

