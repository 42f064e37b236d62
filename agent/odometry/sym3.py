"""Eigen-decomposition of many symmetric 3×3 matrices at once, in closed form.

``np.linalg.eigh`` on an ``(N, 3, 3)`` stack runs LAPACK once per matrix; plane fitting needs
only the three eigenvalues and the smallest one's eigenvector, which Smith's trigonometric
solution of the characteristic cubic (O. K. Smith, "Eigenvalues of a symmetric 3×3 matrix",
CACM 4(4), 1961) and a cross product of two rows of ``A − λ_min·I`` give in a few vector
operations. Accuracy: eigenvalues to ~1e-8 of the largest (the arccos near a double root),
normals as good as ``eigh``'s whenever ``λ_mid − λ_min`` is not tiny — the only case plane
fitting uses them.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

ISOTROPIC_EPS = 1e-30
"""Below this spread (squared, in the matrix's units²) all three eigenvalues are equal."""


def eigen_smallest(cov: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues ascending ``(N, 3)`` and the unit eigenvector of the smallest ``(N, 3)``
    of symmetric ``cov`` ``(N, 3, 3)`` (only the upper triangle is read)."""
    a00, a01, a02 = cov[:, 0, 0], cov[:, 0, 1], cov[:, 0, 2]
    a11, a12, a22 = cov[:, 1, 1], cov[:, 1, 2], cov[:, 2, 2]
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    off = a01 * a01 + a02 * a02 + a12 * a12
    p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off) / 6.0
    p = np.sqrt(p2)
    safe_p = np.where(p2 > ISOTROPIC_EPS, p, 1.0)
    det_b = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    )
    r = np.clip(det_b / (2.0 * safe_p**3), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    middle = 3.0 * q - largest - smallest
    eigval = np.stack([smallest, middle, largest], axis=1)
    # Rows of A − λ_min·I span the plane orthogonal to the eigenvector: cross two of them,
    # keeping the largest of the three products for conditioning.
    r0 = np.stack([a00 - smallest, a01, a02], axis=1)
    r1 = np.stack([a01, a11 - smallest, a12], axis=1)
    r2 = np.stack([a02, a12, a22 - smallest], axis=1)
    candidates = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)
    norms = np.einsum("nkj,nkj->nk", candidates, candidates)
    best = np.argmax(norms, axis=1)
    vec = candidates[np.arange(len(best)), best]
    length = np.sqrt(norms[np.arange(len(best)), best])
    vec = np.where(length[:, None] > 0, vec / np.where(length > 0, length, 1.0)[:, None], 0.0)
    vec[length == 0, 2] = 1.0  # isotropic or rank-deficient beyond a plane: any unit vector
    return eigval, vec
