"""Time integration: velocity Verlet for translation and a symplectic splitting for rigid rotation.

Translation: kick v += F/m dt/2, drift x += v dt, forces, kick v += F/m dt/2 (velocity-dependent
forces see the half-step velocity, as in LIGGGHTS). Rotation: the world angular momentum L gets
the same half kicks with the torque; the drift of the orientation is the free-rotor motion for dt
with the body's full principal inertia (I1, I2, I3), split symmetrically into exact rotations
about the body axes (x/2, y/2, z, y/2, x/2: the NO_SQUISH splitting of Dullweber, Leimkuhler and
McLachlan 1997 / Miller et al. 2002), which conserves |L| exactly and the rotational energy
without drift. Quaternions are (w, x, y, z), body-to-world.
"""
from __future__ import annotations

import jax.numpy as jnp

from ._vec import matvec3, rmatvec3


def quat_mul(a, b):
    """Hamilton product a b of quaternions (..., 4) (w, x, y, z)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_to_matrix(q, xp=jnp):
    """Rotation matrices (..., 3, 3) of unit quaternions q (..., 4) (w, x, y, z), body to world.

    ``xp`` is the array module (jax.numpy, or numpy for the packing generator): the one place this
    formula is written."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.stack([
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def rotate(q, v, xp=jnp):
    """Vectors v (..., 3) rotated by unit quaternions q (..., 4) (body to world)."""
    return matvec3(quat_to_matrix(q, xp), v, xp)


def sphere_positions(pos, quat, bodies, xp=jnp):
    """World centres (S, 3) m of all spheres of one copy: body centres pos (N, 3) m, orientations quat
    (N, 4), ``bodies`` (:class:`~jaxdem.physics.state.Bodies`: sphere_body, sphere_offset)."""
    b = bodies.sphere_body
    return pos[b] + rotate(quat[b], bodies.sphere_offset, xp)


def angular_velocity(quat, angmom, inertia):
    """World angular velocity (N, 3) rad/s from orientations quat (N, 4), world angular momentum angmom
    (N, 3) kg m^2/s and the principal inertia (N, 3) kg m^2 (body frame = principal frame)."""
    R = quat_to_matrix(quat)
    lb = rmatvec3(R, angmom)  # R^T L
    return matvec3(R, lb / inertia)


def _quat_mul_axis(q, c, s, axis):
    """Components of q * (c, s e_axis) (quaternion q as a list of 4 component arrays)."""
    w, x, y, z = q
    if axis == 0:
        return [w * c - x * s, w * s + x * c, y * c + z * s, z * c - y * s]
    if axis == 1:
        return [w * c - y * s, x * c - z * s, w * s + y * c, z * c + x * s]
    return [w * c - z * s, x * c + y * s, y * c - x * s, w * s + z * c]


def free_rotation(quat, angmom, inertia, dt):
    """Advance orientations by dt of torque-free rotation (L fixed in the world frame).

    NO_SQUISH splitting: exact rotations about the body axes x/2, y/2, z, y/2, x/2; each turns the
    orientation by phi = L_body,k / I_k h about body axis k and the body-frame components of the
    (fixed) world L by -phi. Written per component so that XLA fuses the whole splitting into one
    elementwise loop (scatter updates of (N, 4) arrays broke it into ~60 small kernels)."""
    R = quat_to_matrix(quat)
    lb = rmatvec3(R, angmom)
    q = [quat[..., k] for k in range(4)]
    lk = [lb[..., k] for k in range(3)]
    ik = [inertia[..., k] for k in range(3)]
    for axis, frac in ((0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)):
        phi = lk[axis] / ik[axis] * (frac * dt)
        q = _quat_mul_axis(q, jnp.cos(0.5 * phi), jnp.sin(0.5 * phi), axis)
        a, b = (axis + 1) % 3, (axis + 2) % 3
        cp, sp = jnp.cos(phi), jnp.sin(phi)
        lk[a], lk[b] = cp * lk[a] + sp * lk[b], -sp * lk[a] + cp * lk[b]
    norm = jnp.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    return jnp.stack([c / norm for c in q], axis=-1)


def kick(vel, angmom, force, torque, mass, dt_half):
    """Half kick: v += F/m dt/2, L += T dt/2. vel (N, 3) m/s, angmom (N, 3) kg m^2/s, force (N, 3) N,
    torque (N, 3) N m, mass (N,) kg, dt_half (s). Returns (vel, angmom)."""
    return vel + force / mass[:, None] * dt_half, angmom + torque * dt_half


def drift(pos, vel, quat, angmom, inertia, dt):
    """Drift by dt (s): x += v dt (pos, vel (N, 3) m, m/s) and the free rotation of the orientations quat
    (N, 4) (:func:`free_rotation`, angmom (N, 3), inertia (N, 3)). Returns (pos, quat)."""
    return pos + vel * dt, free_rotation(quat, angmom, inertia, dt)
