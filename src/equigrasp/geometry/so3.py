"""Rotations SO(3): hat/vee, exp/log, geodesics, 6D and quaternion charts, uniform draws.

Conventions (binding for the whole package):

- A rotation is a ``(..., 3, 3)`` matrix ``R`` acting on column vectors, ``p_a = R_a_b @ p_b``.
- A rotation vector ``omega`` is ``(..., 3)``: axis times angle in radians, ``R = exp(hat(omega))``.
- Quaternions are **scalar first**, ``(w, x, y, z)``, shape ``(..., 4)``; the matrix->quaternion
  map returns the canonical sign ``w >= 0`` (for ``w == 0`` either sign of the vector part may come).
- The 6D chart (Zhou et al. 2019) is the first two **columns** of ``R``: ``(R[:, 0], R[:, 1])``.

Everything is batched over leading dimensions, works in float32 and float64 and is
differentiable (``log`` away from angle pi, where the axis sign is not defined).
"""

from __future__ import annotations

import math
from fractions import Fraction

import torch

from equigrasp.errors import InvalidInputError

# Taylor branch below this squared angle; the series below are accurate to < 1e-18 there,
# and the closed forms lose at most ~50 ulp just above it.
SERIES_THETA2 = 0.25
_N_TERMS = 8


def check_last_dims(x: torch.Tensor, dims: tuple[int, ...], name: str) -> None:
    """Raise :class:`InvalidInputError` unless ``x`` is a floating tensor ending in ``dims``."""
    if not isinstance(x, torch.Tensor):
        raise InvalidInputError(f"{name} must be a torch.Tensor, got {type(x).__name__}; wrap it with torch.as_tensor")
    if tuple(x.shape[x.dim() - len(dims):]) != dims or x.dim() < len(dims):
        want = "(..., " + ", ".join(map(str, dims)) + ")"
        raise InvalidInputError(f"{name} must have shape {want}, got {tuple(x.shape)}; reshape it to {want}")
    if not x.is_floating_point():
        raise InvalidInputError(f"{name} must be float32 or float64, got {x.dtype}; call .float() or .double()")


def require_generator(generator: object, where: str) -> torch.Generator:
    """Return ``generator`` if it is a :class:`torch.Generator`, else raise :class:`InvalidInputError`.

    Every random draw in equigrasp takes an explicit generator (no global RNG).
    """
    if not isinstance(generator, torch.Generator):
        raise InvalidInputError(
            f"{where} needs generator=torch.Generator (no global RNG), got {type(generator).__name__}; "
            "pass e.g. generator=torch.Generator().manual_seed(0)"
        )
    return generator


def _bernoulli_coeffs() -> list[float]:
    # D(theta) = (1 - (theta/2) cot(theta/2)) / theta^2 = sum_n -(-1)^n B_2n theta^(2n-2) / (2n)!
    b2n = [Fraction(1, 6), Fraction(-1, 30), Fraction(1, 42), Fraction(-1, 30), Fraction(5, 66),
           Fraction(-691, 2730), Fraction(7, 6), Fraction(-3617, 510)]
    return [float(-((-1) ** n) * b / math.factorial(2 * n)) for n, b in enumerate(b2n, start=1)]


_SERIES = {
    "A": [(-1) ** k / math.factorial(2 * k + 1) for k in range(_N_TERMS)],  # sin t / t
    "B": [(-1) ** k / math.factorial(2 * k + 2) for k in range(_N_TERMS)],  # (1 - cos t) / t^2
    "C": [(-1) ** k / math.factorial(2 * k + 3) for k in range(_N_TERMS)],  # (t - sin t) / t^3
    "D": _bernoulli_coeffs(),  # (1 - (t/2) cot(t/2)) / t^2
}


def _horner(coeffs: list[float], x: torch.Tensor) -> torch.Tensor:
    out = torch.full_like(x, coeffs[-1])
    for c in reversed(coeffs[:-1]):
        out = out * x + c
    return out


def rotation_coefficients(theta2: torch.Tensor, names: str) -> tuple[torch.Tensor, ...]:
    """Stable scalar functions of the squared angle ``theta2`` (any shape), in the order of ``names``.

    ``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3``,
    ``D = (1 - (t/2) cot(t/2)) / t^2 = 1/t^2 - (1 + cos t) / (2 t sin t)``.
    Taylor series for ``t^2 < 0.25``, closed forms above; smooth and differentiable at ``t = 0``.
    """
    small = theta2 < SERIES_THETA2
    t2 = torch.where(small, torch.ones_like(theta2), theta2)
    t = torch.sqrt(t2)
    half_sin = torch.sin(0.5 * t)
    closed = {
        "A": lambda: torch.sin(t) / t,
        "B": lambda: 2.0 * half_sin**2 / t2,
        "C": lambda: (t - torch.sin(t)) / (t2 * t),
        "D": lambda: (1.0 - 0.5 * t * torch.cos(0.5 * t) / half_sin) / t2,
    }
    return tuple(torch.where(small, _horner(_SERIES[n], theta2), closed[n]()) for n in names)


def hat(omega: torch.Tensor) -> torch.Tensor:
    """Skew matrix: ``omega (..., 3) -> K (..., 3, 3)`` with ``K @ p == cross(omega, p)``."""
    check_last_dims(omega, (3,), "omega")
    x, y, z = omega.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*omega.shape[:-1], 3, 3)


def vee(K: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`hat`: ``K (..., 3, 3) -> (..., 3)`` from the skew part ``(K - K^T) / 2``."""
    check_last_dims(K, (3, 3), "K")
    return 0.5 * _skew_vector(K)


def _skew_vector(M: torch.Tensor) -> torch.Tensor:
    """``vee(M - M^T)``: for a rotation this is ``2 sin(theta) * axis``."""
    return torch.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1)


def safe_norm(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Euclidean norm whose gradient at 0 is 0 instead of NaN."""
    n2 = (x * x).sum(dim)
    pos = n2 > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, n2, torch.ones_like(n2))), torch.zeros_like(n2))


def exp(omega: torch.Tensor) -> torch.Tensor:
    """Rodrigues: rotation vector ``(..., 3)`` -> rotation matrix ``(..., 3, 3)``.

    ``R = I + A K + B K^2`` with ``K = hat(omega)``; Taylor coefficients near angle 0.
    """
    check_last_dims(omega, (3,), "omega")
    A, B = rotation_coefficients((omega * omega).sum(-1), "AB")
    K = hat(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device)
    return eye + A[..., None, None] * K + B[..., None, None] * (K @ K)


def _angle_parts(R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(w, cos, sin^2, theta)`` with ``w = vee(R - R^T) = 2 sin(theta) axis``, theta by atan2."""
    w = _skew_vector(R)
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    s2 = 0.25 * (w * w).sum(-1)
    theta = torch.atan2(0.5 * safe_norm(w), c)
    return w, c, s2, theta


def log(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix ``(..., 3, 3)`` -> rotation vector ``(..., 3)`` with angle in ``[0, pi]``.

    The angle is ``atan2(sin, cos)``. For ``cos(theta) >= 0`` the axis comes from the skew part
    (with a Taylor series for ``theta / sin(theta)`` near 0); for ``cos(theta) < 0`` it comes from
    the symmetric part ``(R + R^T)/2 = cos(theta) I + (1 - cos(theta)) a a^T`` (largest column),
    its sign from the skew part, so angles at and near pi are exact. At exactly pi the sign of the
    axis is arbitrary (both give the same rotation).
    """
    check_last_dims(R, (3, 3), "R")
    w, c, s2, theta = _angle_parts(R)
    near_pi = c < 0
    # skew branch: omega = theta / (2 sin theta) * w ; theta/sin = atan(x)/x / c with x = s/c
    x2 = s2 / torch.where(near_pi, torch.ones_like(c), c) ** 2
    tiny = (x2 < 0.01) & ~near_pi
    atan_coeffs = [(-1) ** k / (2 * k + 1) for k in range(_N_TERMS)]  # atan(x) / x in x^2
    atan_series = _horner(atan_coeffs, torch.where(tiny, x2, torch.zeros_like(x2)))
    s_safe = torch.sqrt(torch.where(tiny | (s2 <= 0), torch.ones_like(s2), s2))
    ratio = torch.where(tiny, atan_series / torch.where(tiny, c, torch.ones_like(c)), theta / s_safe)
    omega_skew = 0.5 * ratio[..., None] * w
    # symmetric branch: a a^T = (S - cos I) / (1 - cos)
    S = 0.5 * (R + R.transpose(-1, -2))
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    M = (S - c[..., None, None] * eye) / (1.0 - torch.where(near_pi, c, -torch.ones_like(c)))[..., None, None]
    diag = torch.diagonal(M, dim1=-2, dim2=-1)
    i = diag.argmax(-1, keepdim=True)
    col = torch.take_along_dim(M, i[..., None, :], dim=-1)[..., 0]
    d = torch.take_along_dim(diag, i, dim=-1).clamp_min(torch.finfo(R.dtype).tiny)
    axis = col / torch.sqrt(d)
    sign = torch.where((axis * w).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(R.dtype)
    omega_sym = theta[..., None] * sign * axis
    return torch.where(near_pi[..., None], omega_sym, omega_skew)


def geodesic_distance(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """Rotation angle of ``R1^T R2`` in ``[0, pi]``, shape ``(...)``; uses atan2, not acos."""
    check_last_dims(R1, (3, 3), "R1")
    check_last_dims(R2, (3, 3), "R2")
    return _angle_parts(R1.transpose(-1, -2) @ R2)[3]


def slerp(R1: torch.Tensor, R2: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Geodesic interpolation ``R(t) = R1 exp(t log(R1^T R2))``; ``t`` broadcasts with ``(...)``."""
    t = torch.as_tensor(t, dtype=R1.dtype, device=R1.device)
    return R1 @ exp(t[..., None] * log(R1.transpose(-1, -2) @ R2))


def _normalize(v: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    return v / torch.sqrt((v * v).sum(-1, keepdim=True)).clamp_min(eps)


def rot6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """6D ``(..., 6)`` = two column vectors ``(a1, a2)`` -> rotation ``(..., 3, 3)`` by Gram-Schmidt.

    ``b1 = a1/|a1|``, ``b2 = normalise(a2 - (b1.a2) b1)``, ``b3 = b1 x b2``; columns ``[b1 b2 b3]``.
    """
    check_last_dims(d6, (6,), "d6")
    b1 = _normalize(d6[..., :3])
    a2 = d6[..., 3:]
    b2 = _normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """Rotation ``(..., 3, 3)`` -> 6D ``(..., 6)``: first column then second column."""
    check_last_dims(R, (3, 3), "R")
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Quaternion ``(..., 4)``, scalar first ``(w, x, y, z)``, normalised first -> ``(..., 3, 3)``."""
    check_last_dims(q, (4,), "q")
    w, x, y, z = _normalize(q).unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation ``(..., 3, 3)`` -> unit quaternion ``(w, x, y, z)`` with ``w >= 0`` (Shepperd 1978).

    Of the four algebraically equal formulas, the one dividing by the largest of
    ``4w^2, 4x^2, 4y^2, 4z^2`` is taken, so no branch divides by a small number.
    """
    check_last_dims(R, (3, 3), "R")
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s01, s02, s12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    sq = torch.stack([1 + r00 + r11 + r22, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22], -1)
    k = 2.0 * torch.sqrt(sq.clamp_min(0.25))  # = 4 * (selected component); clamp only hits unused rows
    k0, k1, k2, k3 = k.unbind(-1)
    candidates = torch.stack([
        torch.stack([k0 / 4, d21 / k0, d02 / k0, d10 / k0], -1),
        torch.stack([d21 / k1, k1 / 4, s01 / k1, s02 / k1], -1),
        torch.stack([d02 / k2, s01 / k2, k2 / 4, s12 / k2], -1),
        torch.stack([d10 / k3, s02 / k3, s12 / k3, k3 / 4], -1),
    ], -2)
    best = sq.argmax(-1)[..., None, None].expand(*sq.shape[:-1], 1, 4)
    q = torch.take_along_dim(candidates, best, dim=-2)[..., 0, :]
    q = torch.where(q[..., :1] < 0, -q, q)
    return _normalize(q)


def random_rotation(
    n: int | tuple[int, ...],
    *,
    generator: torch.Generator,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Haar-uniform rotations, shape ``(n, 3, 3)`` (or ``(*n, 3, 3)`` for a tuple).

    A normalised 4D standard normal is a uniform unit quaternion, hence a uniform rotation.
    ``generator`` is required (no global RNG); ``device`` defaults to the generator's device.
    """
    require_generator(generator, "random_rotation")
    shape = (n,) if isinstance(n, int) else tuple(n)
    device = generator.device if device is None else device
    q = torch.randn(*shape, 4, generator=generator, dtype=dtype, device=device)
    return quaternion_to_matrix(q)


def orthonormality(rotation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For R (..., 3, 3), in float64: max |R^T R - I| (...) and det R (...) (a rotation: ~0 and 1)."""
    r = rotation.double()
    err = (r.transpose(-1, -2) @ r - torch.eye(3, dtype=r.dtype, device=r.device)).abs().amax(dim=(-1, -2))
    return err, torch.linalg.det(r)


def project_to_so3(M: torch.Tensor) -> torch.Tensor:
    """Closest rotation in Frobenius norm (Procrustes): ``U diag(1, 1, det(U V^T)) V^T``, ``(..., 3, 3)``."""
    check_last_dims(M, (3, 3), "M")
    U, _, Vh = torch.linalg.svd(M)
    det = torch.det(U @ Vh)
    ones = torch.ones_like(det)
    fix = torch.diag_embed(torch.stack([ones, ones, det], -1))
    return U @ fix @ Vh
