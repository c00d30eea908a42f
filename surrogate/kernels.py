"""Fast evaluation of a fitted scikit-learn kernel at new points: the same formulas as
:mod:`sklearn.gaussian_process.kernels`, as plain numpy on the fitted hyper-parameters, without scikit-learn's
per-call validation (which cost ~80 % of a GP prediction of a few points: an MCMC over a GP surrogate calls it
~10^5 times).  Kernels covered: Constant, DotProduct, Exponentiation, Matern (nu 0.5 / 1.5 / 2.5 / inf), RBF,
White, Sum, Product; any other kernel falls back to scikit-learn.  Agreement is checked in
``tests/surrogate/test_kernels_fast.py`` to round-off.

``cross(kernel, X, Y)`` is ``kernel(X, Y)`` for ``Y`` not ``X`` (a WhiteKernel gives zeros there);
``diag(kernel, X)`` is ``kernel.diag(X)``; ``compile_cross(kernel, Y)`` / ``compile_diag(kernel)`` build those
once as closures over the hyper-parameters and the training side (what a GP caches).
``compile_cross_parts`` / ``compile_diag_parts`` do the same for P kernels of one structure and different
hyper-parameters (a GP's hyper-parameter draws), all P in one call.
"""
from __future__ import annotations

import numpy as np
from sklearn.gaussian_process import kernels as K

__all__ = ["cross", "diag", "compile_cross", "compile_diag", "compile_cross_parts", "compile_diag_parts"]


def _matern(d, nu):
    if nu == 0.5:
        return np.exp(-d)
    if nu == 1.5:
        t = np.sqrt(3.0) * d
        return (1.0 + t) * np.exp(-t)
    if nu == 2.5:
        t = np.sqrt(5.0) * d
        return (1.0 + t + t * t / 3.0) * np.exp(-t)
    if np.isinf(nu):
        return np.exp(-0.5 * d * d)
    return None


def compile_cross(kernel, Y, length_scale_factors=None):
    """``f(X) = kernel(X, Y)`` for the fixed training points ``Y`` (their side precomputed once).  With
    ``length_scale_factors`` (P,): ``(P, len(X), len(Y))``, the kernel with every Matern / RBF length scale times
    each factor (the other parts broadcast), for :func:`surrogate.gp.integrate_length_scales` in one call."""
    Y = np.asarray(Y, float)
    fac = None if length_scale_factors is None else np.asarray(length_scale_factors, float)[:, None, None]
    if isinstance(kernel, (K.Sum, K.Product)):
        f1, f2 = compile_cross(kernel.k1, Y, length_scale_factors), compile_cross(kernel.k2, Y, length_scale_factors)
        return (lambda X: f1(X) + f2(X)) if isinstance(kernel, K.Sum) else (lambda X: f1(X) * f2(X))
    if isinstance(kernel, K.ConstantKernel):
        c, n = float(kernel.constant_value), len(Y)
        return lambda X: np.full((len(X), n), c)
    if isinstance(kernel, K.WhiteKernel):
        n = len(Y)
        return lambda X: np.zeros((len(X), n))
    if isinstance(kernel, K.DotProduct):
        s2, YT = float(kernel.sigma_0) ** 2, Y.T.copy()
        return lambda X: X @ YT + s2
    if isinstance(kernel, K.Exponentiation):
        f, p = compile_cross(kernel.kernel, Y, length_scale_factors), kernel.exponent
        return lambda X: f(X) ** p
    stationary = isinstance(kernel, K.RBF) and not isinstance(kernel, K.Matern)
    if isinstance(kernel, K.Matern) and kernel.nu in (0.5, 1.5, 2.5, np.inf) or stationary:
        ls = np.asarray(kernel.length_scale, float)
        B = Y / ls
        BT, b2 = B.T.copy(), (B * B).sum(1)[None, :]
        nu = np.inf if stationary else kernel.nu

        def f(X):
            A = X / ls
            d = np.sqrt(np.clip((A * A).sum(1)[:, None] + b2 - 2.0 * A @ BT, 0.0, None))
            return _matern(d if fac is None else d[None] / fac, nu)
        return f
    if fac is not None:
        return lambda X: np.stack([kernel.clone_with_theta(_scaled_theta(kernel, f))(X, Y) for f in fac[:, 0, 0]])
    return lambda X: kernel(X, Y)


def _scaled_theta(kernel, f: float) -> np.ndarray:
    """``kernel.theta`` with every length scale times ``f`` (log scale)."""
    theta, k = kernel.theta.copy(), 0
    for h in kernel.hyperparameters:
        if "length_scale" in h.name:
            theta[k:k + h.n_elements] += np.log(f)
        k += h.n_elements
    return theta


def compile_diag(kernel):
    """``f(X) = kernel.diag(X)``."""
    if isinstance(kernel, (K.Sum, K.Product)):
        f1, f2 = compile_diag(kernel.k1), compile_diag(kernel.k2)
        return (lambda X: f1(X) + f2(X)) if isinstance(kernel, K.Sum) else (lambda X: f1(X) * f2(X))
    if isinstance(kernel, (K.ConstantKernel, K.WhiteKernel)):
        c = float(kernel.constant_value if isinstance(kernel, K.ConstantKernel) else kernel.noise_level)
        return lambda X: np.full(len(X), c)
    if isinstance(kernel, K.DotProduct):
        s2 = float(kernel.sigma_0) ** 2
        return lambda X: (X * X).sum(1) + s2
    if isinstance(kernel, K.Exponentiation):
        f, p = compile_diag(kernel.kernel), kernel.exponent
        return lambda X: f(X) ** p
    if isinstance(kernel, (K.Matern, K.RBF)):
        return lambda X: np.ones(len(X))
    return kernel.diag


def cross(kernel, X, Y):
    """``kernel(X, Y)`` (``Y`` the training points, not ``X``)."""
    return compile_cross(kernel, Y)(np.asarray(X, float))


def diag(kernel, X):
    """``kernel.diag(X)``."""
    return compile_diag(kernel)(np.asarray(X, float))


def compile_cross_parts(kernels, Y):
    """``f(X)`` = ``(P, len(X), len(Y))``: ``kernels[p](X, Y)`` for P kernels of one structure (the same tree,
    other hyper-parameters: :func:`surrogate.gp.sample_hyperparameters`'s draws), in one call."""
    Y = np.asarray(Y, float)
    P, n = len(kernels), len(Y)
    f = _cross_parts(list(kernels), Y)
    return lambda X: np.broadcast_to(f(X), (P, len(X), n))


def _cross_parts(ks, Y):
    k0 = ks[0]
    if isinstance(k0, (K.Sum, K.Product)):
        f1, f2 = _cross_parts([k.k1 for k in ks], Y), _cross_parts([k.k2 for k in ks], Y)
        return (lambda X: f1(X) + f2(X)) if isinstance(k0, K.Sum) else (lambda X: f1(X) * f2(X))
    if isinstance(k0, K.ConstantKernel):
        c = np.array([float(k.constant_value) for k in ks])[:, None, None]
        return lambda X: c
    if isinstance(k0, K.WhiteKernel):
        return lambda X: np.zeros((1, len(X), len(Y)))
    if isinstance(k0, K.DotProduct):
        s2, YT = np.array([float(k.sigma_0) ** 2 for k in ks])[:, None, None], Y.T.copy()
        return lambda X: (X @ YT)[None] + s2
    if isinstance(k0, K.Exponentiation):
        f, p = _cross_parts([k.kernel for k in ks], Y), k0.exponent
        return lambda X: f(X) ** p
    stationary = isinstance(k0, K.RBF) and not isinstance(k0, K.Matern)
    if isinstance(k0, K.Matern) and k0.nu in (0.5, 1.5, 2.5, np.inf) or stationary:
        ls = np.stack([np.broadcast_to(np.asarray(k.length_scale, float), (Y.shape[1],)) for k in ks])[:, None, :]
        B = Y[None] / ls  # (P, n, d)
        BT, b2 = B.transpose(0, 2, 1).copy(), (B * B).sum(-1)[:, None, :]
        nu = np.inf if stationary else k0.nu

        def f(X):
            A = X[None] / ls
            d2 = (A * A).sum(-1)[:, :, None] + b2 - 2.0 * A @ BT
            return _matern(np.sqrt(np.clip(d2, 0.0, None)), nu)
        return f
    return lambda X: np.stack([k(X, Y) for k in ks])


def compile_diag_parts(kernels):
    """``f(X)`` = ``(P, len(X))``: ``kernels[p].diag(X)`` for P kernels of one structure, in one call."""
    P = len(kernels)
    f = _diag_parts(list(kernels))
    return lambda X: np.broadcast_to(f(X), (P, len(X)))


def _diag_parts(ks):
    k0 = ks[0]
    if isinstance(k0, (K.Sum, K.Product)):
        f1, f2 = _diag_parts([k.k1 for k in ks]), _diag_parts([k.k2 for k in ks])
        return (lambda X: f1(X) + f2(X)) if isinstance(k0, K.Sum) else (lambda X: f1(X) * f2(X))
    if isinstance(k0, (K.ConstantKernel, K.WhiteKernel)):
        c = np.array([float(k.constant_value if isinstance(k, K.ConstantKernel) else k.noise_level)
                      for k in ks])[:, None]
        return lambda X: c
    if isinstance(k0, K.DotProduct):
        s2 = np.array([float(k.sigma_0) ** 2 for k in ks])[:, None]
        return lambda X: (X * X).sum(1)[None] + s2
    if isinstance(k0, K.Exponentiation):
        f, p = _diag_parts([k.kernel for k in ks]), k0.exponent
        return lambda X: f(X) ** p
    if isinstance(k0, (K.Matern, K.RBF)):
        return lambda X: np.ones((1, len(X)))
    return lambda X: np.stack([k.diag(X) for k in ks])
