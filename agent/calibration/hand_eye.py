"""The rotation between two displacement series about the spin axis, with the FC's bias measured.

Per window k (the LiDAR's body frame at the window's start, horizontal components, metres):

    d_fc_k = R(ε) d_lidar_k + λ·a_k + G_k b̄_k + w_k + (u_k+1 − u_k)

``G_k`` (2×3, seconds) is ∫ R(t_k)ᵀ P R(t) dt over the window (P: onto the horizontal): how a
body-frame velocity bias adds up while the body turns and tilts; b̄_k is the bias averaged over
the window, b(t) an Ornstein–Uhlenbeck process per axis (stationary σ_b, correlation time τ) on
top of a part that stays put for the flight. λ is the FC's clock lag (s), ``a_k`` how the FC's
displacement changes per second of lag (the velocity change over the window): a real FC's
latency, and a forward-Euler integration's half step. w is white (σ_w: the FC's velocity noise
integrated over a window), u white in position (σ_p: the LiDAR odometry's pose noise, which
enters two neighbouring windows with opposite signs).

For given noise levels the generalised least-squares (ε, λ) and ε's standard error are exact
for this model. The levels are not assumed: σ_w is profiled, and (σ_b/σ_w, σ_p/σ_w, τ) run over
a log-spaced grid weighted by their restricted (REML) likelihood — ε and λ integrated out, so a
bias that reads like a rotation is not mistaken for a small one — times a broad prior on σ_b and
τ (:class:`~agent.calibration.fc_prior.FcBiasPrior`). ε and σ are the posterior mean and
standard deviation over that grid: σ grows when the data cannot tell a rotation from a bias (an
orbit that keeps the same body-frame direction of travel), and shrinks when the flight separates
them (brisk reversals, which flip the rotation's signature but not the bias's).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from agent.calibration.fc_prior import SIGMA_SPREAD_FACTOR, TIME_SPREAD_FACTOR, FcBiasPrior

FloatArray = npt.NDArray[np.float64]

TIME_GRID_FACTORS = tuple(2.0**k for k in range(-3, 4))
"""Correlation times tried, as factors of the prior's: ×1/8 … ×8."""
BIAS_RATIO_GRID = np.logspace(-1.5, 3.5, 41)
"""σ_b·(1 s)/σ_w tried: from a bias far below the white noise (an RTK-grade FC) to a few
thousand times above it (a drifting optical flow against a clean IMU-grade velocity noise)."""
POSITION_RATIO_GRID = (0.0, 0.35, 0.7, 1.4, 2.8)
"""σ_p/σ_w tried: from no pose noise to a LiDAR odometry three times noisier than the FC's
velocity noise over a window."""
STEADY_SHARE = 1.0
"""Variance of a part of the bias that stays put for the whole flight, as a share of σ_b²: a
flow sensor's scale error on one floor, a misaligned IMU, a draught. An OU process alone would
let 60 s of data average the bias's level out, which an orbit — always flying the same way in
the body frame, where a steady bias and a zero-angle error look alike — cannot."""
LINEARISATION_PASSES = 3
"""Gauss–Newton passes in ε at most (the model is linear in ε to 1e-6 for ε below a few
degrees)."""
LINEARISED_RAD = 1e-8
"""A pass that moves ε less than this (≈ 6e-7°) ends the iteration."""
ODOMETRY_ROTATION_SIGMA_RAD = math.radians(0.016)
"""What the motion method's σ adds in quadrature for the LiDAR odometry itself: at the true zero
angle, its displacements over a flight are turned off the truth's by ≈ 0.02° (its heading
against its own track, which is exactly how a zero-angle error shows), more than their
sweep-to-sweep noise allows. 0.016° is that excess as an RMS over the benchmark's tuning
manoeuvres (the odometry's rotation against the ground truth, its statistical σ taken out)."""
MIN_WHITE_M = 1e-5
"""Floor of the white noise σ_w (m): below any real sensor, keeps the algebra finite."""


@dataclass(frozen=True, slots=True)
class Windows:
    """Displacements over N consecutive windows: FC and LiDAR (N, 2) m in the body frame at each
    window's start, the windows' mid times (N,) s and widths (N,) s, the bias gains G (N, 2, 3)
    s, the FC displacements' change per second of FC clock lag (N, 2) m/s, and the heading at
    each window edge (N + 1,) rad."""

    d_fc: FloatArray
    d_lidar: FloatArray
    t_s: FloatArray
    width_s: FloatArray
    bias_gain_s: FloatArray
    lag_gain_m_s: FloatArray
    edge_heading_rad: FloatArray

    def __len__(self) -> int:
        return int(self.t_s.size)


@dataclass(frozen=True, slots=True)
class RotationFit:
    """ε (rad, d_fc = R(ε) d_lidar) with its 1σ, and the noise levels the data chose (posterior
    means): the FC bias's σ_b (m/s) and τ (s), the white σ_w and the pose noise σ_p (m)."""

    epsilon_rad: float
    sigma_rad: float
    bias_sigma_m_s: float
    bias_time_s: float
    white_m: float
    pose_m: float


def _perp(d: FloatArray) -> FloatArray:
    """∂(R(ε) d)/∂ε at ε = 0: d turned by +90° (N, 2)."""
    return np.stack([-d[:, 1], d[:, 0]], axis=1)


def _rotate(d: FloatArray, angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.asarray(d @ np.array([[c, -s], [s, c]]).T)


def _window_ou_covariance(t_s: FloatArray, width_s: FloatArray, time_s: float) -> FloatArray:
    """Covariance (N, N) of a unit-σ OU process averaged over each window (exact for windows
    that do not overlap)."""
    tau = time_s
    lag = np.abs(t_s[:, None] - t_s[None, :])
    half = width_s / (2.0 * tau)
    shape = 2.0 * np.sinh(half) * tau / width_s  # e^{W/2τ} − e^{−W/2τ}, over W/τ
    cross = np.exp(-lag / tau) * shape[:, None] * shape[None, :]
    same = 2.0 * tau / width_s * (1.0 - tau / width_s * (1.0 - np.exp(-width_s / tau)))
    np.fill_diagonal(cross, same)
    return np.asarray(cross)


def bias_covariance(windows: Windows, time_s: float) -> FloatArray:
    """Covariance (2N, 2N) of the stacked G_k b̄_k for a unit-σ OU bias of correlation ``time_s``;
    row 2k + a is window k's axis a."""
    corr = _window_ou_covariance(windows.t_s, windows.width_s, time_s) + STEADY_SHARE
    G = windows.bias_gain_s
    n = len(windows)
    return np.asarray(np.einsum("ij,iac,jbc->iajb", corr, G, G).reshape(2 * n, 2 * n))


def pose_covariance(windows: Windows) -> FloatArray:
    """Covariance (2N, 2N) of the stacked R_kᵀ(u_k+1 − u_k) for unit-σ horizontal pose noise u."""
    n = len(windows)
    h = windows.edge_heading_rad
    c, s = np.cos(h[:-1]), np.sin(h[:-1])
    Rt = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)  # R_kᵀ, (N, 2, 2)
    D = np.zeros((n, 2, n + 1, 2))
    idx = np.arange(n)
    D[idx, :, idx + 1, :] = Rt
    D[idx, :, idx, :] = -Rt
    D2 = D.reshape(2 * n, 2 * (n + 1))
    return np.asarray(D2 @ D2.T)


def _log_prior(bias_sigma_m_s: FloatArray, time_s: float, prior: FcBiasPrior) -> FloatArray:
    a = np.log(bias_sigma_m_s / prior.sigma_m_s) / math.log(SIGMA_SPREAD_FACTOR)
    b = math.log(time_s / prior.time_s) / math.log(TIME_SPREAD_FACTOR)
    return np.asarray(-0.5 * (a**2 + b**2))


@dataclass(frozen=True, slots=True)
class _Cell:
    """One (σ_p/σ_w, τ) of the grid: the whitening W (C/σ_w² = A + ρK ↦ diag(1 + ρλ) after W)."""

    whiten: FloatArray
    lam: FloatArray
    logdet_A: float
    time_s: float
    pose_ratio: float


def _cell(K_bias: FloatArray, A: FloatArray, time_s: float, pose_ratio: float) -> _Cell:
    L = np.linalg.cholesky(A)
    Li = scipy.linalg.solve_triangular(L, np.eye(L.shape[0]), lower=True)
    K_hat = Li @ K_bias @ Li.T
    lam, Q = np.linalg.eigh(0.5 * (K_hat + K_hat.T))
    logdet_A = 2.0 * float(np.sum(np.log(np.diag(L))))
    return _Cell(Q.T @ Li, np.clip(lam, 0.0, None), logdet_A, time_s, pose_ratio)


def _grid_rows(y: FloatArray, X: FloatArray, cell: _Cell, prior: FcBiasPrior) -> FloatArray:
    """Per σ_b/σ_w of the grid, for C = σ_w²(A + ρ K_bias) and fixed effects X (n, p) whose
    first column is ε's: log posterior (REML), ε step, its variance, σ_b, τ, σ_w, σ_p."""
    n, p = X.shape
    y_t, X_t = cell.whiten @ y, cell.whiten @ X
    rho = BIAS_RATIO_GRID[:, None] ** 2
    inv_d = 1.0 / (1.0 + rho * cell.lam[None, :])  # eigenvalues of σ_w² C⁻¹, whitened
    info1 = (inv_d @ (X_t[:, :, None] * X_t[:, None, :]).reshape(n, p * p)).reshape(-1, p, p)
    cross = inv_d @ (X_t * y_t[:, None])
    cov1 = np.linalg.inv(info1)
    beta = np.einsum("rab,rb->ra", cov1, cross)
    rss1 = inv_d @ y_t**2 - np.einsum("ra,ra->r", beta, cross)
    white2 = np.maximum(rss1 / (n - p), MIN_WHITE_M**2)
    loglik = -0.5 * (
        (n - p) * np.log(white2)
        - np.sum(np.log(inv_d), axis=1)
        + cell.logdet_A
        + np.linalg.slogdet(info1)[1]
    )
    bias_sigma = np.sqrt(rho[:, 0] * white2)
    white = np.sqrt(white2)
    return np.stack(
        [
            loglik + _log_prior(bias_sigma, cell.time_s, prior),
            beta[:, 0],
            white2 * cov1[:, 0, 0],
            bias_sigma,
            np.full_like(bias_sigma, cell.time_s),
            white,
            white * cell.pose_ratio,
        ],
        axis=1,
    )


def _design(windows: Windows, eps_rad: float) -> tuple[FloatArray, FloatArray]:
    """Residual y (2N,) at ``eps_rad`` and the fixed effects' columns (2N, 2): ε, FC clock lag."""
    r_lidar = _rotate(windows.d_lidar, eps_rad)
    y = (windows.d_fc - r_lidar).reshape(-1)
    X = np.stack([_perp(r_lidar).reshape(-1), windows.lag_gain_m_s.reshape(-1)], axis=1)
    return y, X


def fit_rotation(windows: Windows, prior: FcBiasPrior | None = None) -> RotationFit:
    """ε and its σ over the noise-level grid (see the module docstring)."""
    prior = prior or FcBiasPrior()
    K_pose = pose_covariance(windows)
    eye = np.eye(K_pose.shape[0])
    K_bias = {f: bias_covariance(windows, prior.time_s * f) for f in TIME_GRID_FACTORS}
    cells = [
        _cell(K_bias[f], eye + p**2 * K_pose, prior.time_s * f, p)
        for p in POSITION_RATIO_GRID
        for f in TIME_GRID_FACTORS
    ]
    eps_c = 0.0
    for _ in range(LINEARISATION_PASSES):
        y, X = _design(windows, eps_c)
        grid = np.concatenate([_grid_rows(y, X, cell, prior) for cell in cells])
        w = np.exp(grid[:, 0] - grid[:, 0].max())
        w /= w.sum()
        step = float(w @ grid[:, 1])
        var = float(w @ (grid[:, 2] + (grid[:, 1] - step) ** 2))
        eps_c += step
        if abs(step) < LINEARISED_RAD:
            break
    return RotationFit(
        epsilon_rad=eps_c,
        sigma_rad=math.sqrt(var),
        bias_sigma_m_s=float(w @ grid[:, 3]),
        bias_time_s=float(w @ grid[:, 4]),
        white_m=float(w @ grid[:, 5]),
        pose_m=float(w @ grid[:, 6]),
    )


def rotation_sigma(
    windows: Windows,
    *,
    bias_sigma_m_s: float,
    bias_time_s: float,
    white_m: float,
    pose_m: float,
) -> float:
    """The GLS σ of ε (rad) that ``windows`` would give with known noise levels, the FC's clock
    lag estimated alongside; only their FC displacements are used (no odometry needed: the
    LiDAR's would be the same turned by ε)."""
    _, X = _design(dataclasses.replace(windows, d_lidar=windows.d_fc), 0.0)
    C = bias_sigma_m_s**2 * bias_covariance(windows, bias_time_s)
    C += pose_m**2 * pose_covariance(windows)
    C[np.diag_indices_from(C)] += max(white_m, MIN_WHITE_M) ** 2
    info = X.T @ np.linalg.solve(C, X)
    try:
        var = float(np.linalg.inv(info)[0, 0])
    except np.linalg.LinAlgError:
        return math.inf
    return math.sqrt(var) if var > 0.0 else math.inf
