"""Localizability of a 2-D point set: PCA normals and the point-to-line information matrix.

Normals: the smaller principal axis of the covariance of each point's k nearest valid points
(itself included). Point-to-line Jacobian row of point p with normal n (pose x, y, yaw at the
identity): J = [nx, ny, nx (-py) + ny px]; H = sum J^T J (3 x 3, units: 1, 1 and m^2 on yaw).
Normalised eigenvalues are eigenvalues / number of points with a normal (per-point
information). The yaw marginal information is the Schur complement
H_yy - H_yt H_tt^-1 H_ty per point (m^2). Degeneracy is lambda_min / lambda_max of sum n n^T.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct


@dataclass(frozen=True)
class LocalizabilityConfig:
    """docs/method.md, "Registration and route state" and "Reliability model"."""

    k: int = 8
    """Neighbours (the point included) of the normal PCA."""
    weak_eigenvalue: float = 0.02
    """Weak if any normalised eigenvalue is below this ..."""
    weak_condition: float = 250.0
    """... or the condition number is above this."""

    def __post_init__(self) -> None:
        if self.k < 3:
            raise ValueError(f"k must be >= 3, got {self.k}")


DEFAULT_LOC = LocalizabilityConfig()


@struct.dataclass
class Localizability:
    """Per point set ([...] = the leading axes of the input)."""

    eigenvalues: jnp.ndarray  # [..., 3] ascending eigenvalues of H
    normalised: jnp.ndarray  # [..., 3] eigenvalues / points with a normal
    weakest: jnp.ndarray  # [..., 3] unit eigenvector of the smallest eigenvalue (x, y, yaw)
    condition: jnp.ndarray  # [...] lambda_max / lambda_min (capped at 1e12)
    yaw_information: jnp.ndarray  # [...] m^2, Schur complement of yaw per point
    degeneracy: jnp.ndarray  # [...] lambda_min / lambda_max of sum n n^T, [0, 1]
    weak: jnp.ndarray  # [...] bool, weak localizability (docs/method.md)
    count: jnp.ndarray  # [...] int32 points with a normal


def normals(points: jnp.ndarray, mask: jnp.ndarray, k: int = DEFAULT_LOC.k):
    """PCA normals of points [B, N, 2] (mask [B, N]) -> (normals [B, N, 2], ok [B, N]).

    ok: the point is valid and at least 3 valid points (itself included) support its PCA.
    """
    n = points.shape[-2]
    kk = min(k, n)
    d2 = jnp.sum((points[..., :, None, :] - points[..., None, :, :]) ** 2, axis=-1)
    d2 = jnp.where(mask[..., None, :], d2, jnp.inf)
    neg, idx = jax.lax.top_k(-d2, kk)  # [B, N, k]
    w = jnp.isfinite(neg).astype(jnp.float32)
    nb = jnp.take_along_axis(points[..., None, :, :], idx[..., None], axis=-2)  # [B, N, k, 2]
    cnt = jnp.sum(w, -1)
    mean = jnp.sum(w[..., None] * nb, -2) / jnp.maximum(cnt, 1.0)[..., None]
    c = (nb - mean[..., None, :]) * w[..., None]
    sxx = jnp.sum(c[..., 0] ** 2, -1)
    syy = jnp.sum(c[..., 1] ** 2, -1)
    sxy = jnp.sum(c[..., 0] * c[..., 1], -1)
    axis = 0.5 * jnp.arctan2(2.0 * sxy, sxx - syy)  # direction of the larger spread
    nrm = jnp.stack([-jnp.sin(axis), jnp.cos(axis)], axis=-1)
    return nrm, mask & (cnt >= 3)


def localizability(
    points: jnp.ndarray, mask: jnp.ndarray, cfg: LocalizabilityConfig = DEFAULT_LOC
) -> Localizability:
    """Localizability of point sets [..., N, 2] metres in their own frame (mask [..., N])."""
    if points.shape[-1] != 2 or mask.shape != points.shape[:-1]:
        raise ValueError(
            f"points [..., N, 2] and mask [..., N] expected, got {points.shape}, {mask.shape}"
        )
    lead = points.shape[:-2]
    p = points.reshape((-1,) + points.shape[-2:]).astype(jnp.float32)
    m = mask.reshape((-1, points.shape[-2])).astype(bool)
    p = jnp.where(m[..., None], p, 0.0)
    nrm, ok = normals(p, m, cfg.k)
    w = ok.astype(jnp.float32)
    j = (
        jnp.stack(
            [nrm[..., 0], nrm[..., 1], -nrm[..., 0] * p[..., 1] + nrm[..., 1] * p[..., 0]], axis=-1
        )
        * w[..., None]
    )
    h = jnp.einsum("bni,bnj->bij", j, j)
    count = jnp.sum(ok, -1).astype(jnp.int32)
    per = 1.0 / jnp.maximum(count, 1).astype(jnp.float32)
    evals, evecs = jnp.linalg.eigh(h)
    evals = jnp.maximum(evals, 0.0)
    weakest = evecs[..., :, 0]
    sign = jnp.sign(jnp.take_along_axis(weakest, jnp.argmax(jnp.abs(weakest), -1)[..., None], -1))
    weakest = weakest * jnp.where(sign == 0, 1.0, sign)
    cond = jnp.where(
        evals[..., 0] > evals[..., 2] * 1e-12,
        evals[..., 2] / jnp.maximum(evals[..., 0], 1e-30),
        1e12,
    )
    cond = jnp.where(evals[..., 2] > 0, cond, 1e12)
    htt = h[..., :2, :2]
    hty = h[..., :2, 2]
    det = htt[..., 0, 0] * htt[..., 1, 1] - htt[..., 0, 1] ** 2
    # H_tt^-1 h_ty via the 2 x 2 adjugate; a singular H_tt leaves no yaw information to split off
    sol_x = htt[..., 1, 1] * hty[..., 0] - htt[..., 0, 1] * hty[..., 1]
    sol_y = htt[..., 0, 0] * hty[..., 1] - htt[..., 0, 1] * hty[..., 0]
    schur = h[..., 2, 2] - (hty[..., 0] * sol_x + hty[..., 1] * sol_y) / jnp.where(
        det > 1e-9, det, 1.0
    )
    schur = jnp.where(det > 1e-9, jnp.maximum(schur, 0.0), 0.0)
    tr = htt[..., 0, 0] + htt[..., 1, 1]
    disc = jnp.sqrt(
        jnp.maximum((htt[..., 0, 0] - htt[..., 1, 1]) ** 2 + 4 * htt[..., 0, 1] ** 2, 0.0)
    )
    lmax, lmin = 0.5 * (tr + disc), jnp.maximum(0.5 * (tr - disc), 0.0)
    degeneracy = jnp.where(lmax > 0, lmin / jnp.where(lmax > 0, lmax, 1.0), 0.0)
    normalised = evals * per[..., None]
    weak = jnp.any(normalised < cfg.weak_eigenvalue, -1) | (cond > cfg.weak_condition)

    def out(x):
        return x.reshape(lead + x.shape[1:])

    return Localizability(
        eigenvalues=out(evals), normalised=out(normalised), weakest=out(weakest),
        condition=out(cond), yaw_information=out(schur * per), degeneracy=out(degeneracy),
        weak=out(weak), count=out(count),
    )  # fmt: skip
