"""B-spline smoothing of the planned polyline and the leader reference flown along it (reconstruction section 10).

The control polygon is the waypoints densified with points at 1/4 and 3/4 of every leg; the curve is the clamped
cubic B-spline with uniform knots over it. It starts and ends at the first and last waypoints, cuts each corner by
a few metres only (the 1/4-3/4 points pin it to the legs) and, by the convex-hull property, keeps |theta| close to
the legs' theta_max. The curve is reparametrised by arc length and flown at constant speed V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from guidance.leader import ReferencePoint

if TYPE_CHECKING:
    from scipy.interpolate import BSpline

FloatArray = npt.NDArray[np.float64]


def densified_control_points(waypoints_m: FloatArray) -> FloatArray:
    """Waypoints (k+1, 3) -> control polygon (3k+1, 3) with extra points at 1/4 and 3/4 of every leg."""
    w = np.asarray(waypoints_m, dtype=float)
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
        raise ValueError(f"waypoints_m must be (k+1, 3) with k >= 1, got shape {w.shape}")
    d = np.diff(w, axis=0)
    pts = np.stack([w[:-1], w[:-1] + 0.25 * d, w[:-1] + 0.75 * d], axis=1).reshape(-1, 3)
    return np.vstack([pts, w[-1:]])


def clamped_cubic(control_m: FloatArray) -> BSpline:
    """Clamped cubic B-spline with uniform interior knots on [0, 1] over the control points (n >= 4)."""
    # scipy.interpolate (about 0.5 s to import) is loaded when a path is smoothed, not with planner.plan
    from scipy.interpolate import BSpline

    n = control_m.shape[0]
    interior = np.linspace(0.0, 1.0, n - 2)[1:-1]
    t = np.concatenate([np.zeros(4), interior, np.ones(4)])
    return BSpline(t, control_m, 3, extrapolate=False)


class SmoothedPath:
    """Arc-length parametrised clamped cubic B-spline through the densified waypoints.

    Parameters
    ----------
    waypoints_m : (k+1, 3) polyline [m], paper frame.
    samples_per_span : quadrature density of the arc-length table.
    """

    def __init__(self, waypoints_m: FloatArray, samples_per_span: int = 400) -> None:
        from scipy.interpolate import CubicSpline

        self.waypoints_m = np.asarray(waypoints_m, dtype=float)
        self.control_m = densified_control_points(self.waypoints_m)
        self.spline = clamped_cubic(self.control_m)
        self.d1 = self.spline.derivative(1)
        self.d2 = self.spline.derivative(2)
        n_span = self.control_m.shape[0] - 3
        u = np.linspace(0.0, 1.0, n_span * samples_per_span + 1)
        speed = np.linalg.norm(self.d1(u), axis=1)
        s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
        self._u_of_s = CubicSpline(s, u)  # smooth inverse: velocities stay consistent with positions
        self.length_m = float(s[-1])

    def u_of_s(self, s_m: FloatArray) -> FloatArray:
        """Spline parameter at arc lengths s (clipped to [0, length])."""
        return np.asarray(np.clip(self._u_of_s(np.clip(s_m, 0.0, self.length_m)), 0.0, 1.0), dtype=float)

    def geometry(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position (N, 3), unit tangent T = dp/ds (N, 3) and d2p/ds2 (N, 3) [1/m] at arc lengths s (N,)."""
        u = self.u_of_s(np.atleast_1d(np.asarray(s_m, dtype=float)))
        p = self.spline(u)
        c1 = self.d1(u)
        c2 = self.d2(u)
        sp = np.linalg.norm(c1, axis=1, keepdims=True)
        tan = c1 / sp
        k = (c2 - np.sum(c2 * tan, axis=1, keepdims=True) * tan) / sp**2
        return p, tan, k

    def project_s(self, points_m: FloatArray, spacing_m: float = 0.5) -> FloatArray:
        """Arc length of the curve point nearest to each point, searched in order along the curve (N,) [m]."""
        s = np.linspace(0.0, self.length_m, int(math.ceil(self.length_m / spacing_m)) + 1)
        p = self.spline(self.u_of_s(s))
        out = []
        lo = 0
        for q in np.atleast_2d(points_m):
            d = np.linalg.norm(p[lo:] - q, axis=1)
            j = lo + int(np.argmin(d))
            fine = np.linspace(max(0.0, s[j] - spacing_m), min(self.length_m, s[j] + spacing_m), 201)
            pf = self.spline(self.u_of_s(fine))
            out.append(float(fine[int(np.argmin(np.linalg.norm(pf - q, axis=1)))]))
            lo = j
        return np.array(out)


def angles_from_tangent(
    tan: FloatArray, k: FloatArray, speed_mps: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(theta, psi (unwrapped), theta_dot, psi_dot) from unit tangents and d2p/ds2 at speed V (section 10)."""
    theta = np.arcsin(np.clip(tan[:, 1], -1.0, 1.0))
    psi = np.unwrap(np.arctan2(-tan[:, 2], tan[:, 0]))
    ct = np.maximum(np.cos(theta), 1e-9)
    theta_dot = speed_mps * k[:, 1] / ct
    h2 = np.maximum(tan[:, 0] ** 2 + tan[:, 2] ** 2, 1e-18)
    psi_dot = speed_mps * (-k[:, 2] * tan[:, 0] + tan[:, 2] * k[:, 0]) / h2
    return theta, psi, theta_dot, psi_dot


@dataclass(frozen=True, slots=True)
class SplineLeaderReference:
    """Leader reference (guidance.leader.LeaderReference) flying ``path`` at constant ``speed_mps``.

    sample(t): p = curve(V t), v = V T, a = V^2 d2p/ds2 (kinematic, gravity excluded). Outside [0, duration_s]
    the end (start) velocity is held and the position extrapolated along it, with zero acceleration.
    """

    path: SmoothedPath
    speed_mps: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise ValueError(f"leader speed_mps={self.speed_mps} must be finite and > 0")

    @property
    def duration_s(self) -> float:
        """Time to fly the smoothed path [s]."""
        return self.path.length_m / self.speed_mps

    def sample_many(self, t_s: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised sample: p (N, 3) [m], v (N, 3) [m/s], a (N, 3) [m/s^2] at times t (N,) [s]."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        tc = np.clip(t, 0.0, self.duration_s)
        p, tan, k = self.path.geometry(self.speed_mps * tc)
        v = self.speed_mps * tan
        a = self.speed_mps**2 * k
        out = (t < 0.0) | (t > self.duration_s)
        if np.any(out):
            p = p + v * (t - tc)[:, None]
            a = np.where(out[:, None], 0.0, a)
        return p, v, a

    def sample(self, t_s: float) -> ReferencePoint:
        """Desired leader state at t_s (paper frame)."""
        p, v, a = self.sample_many([t_s])
        return ReferencePoint(p[0], v[0], a[0])

    def angles(self, t_s: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(theta, psi, theta_dot, psi_dot) of the reference at times t (N,) [rad, rad/s]; rates 0 outside."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        tc = np.clip(t, 0.0, self.duration_s)
        _, tan, k = self.path.geometry(self.speed_mps * tc)
        th, ps, thd, psd = angles_from_tangent(tan, k, self.speed_mps)
        out = (t < 0.0) | (t > self.duration_s)
        return th, ps, np.where(out, 0.0, thd), np.where(out, 0.0, psd)


def polyline_distance_m(points_m: FloatArray, waypoints_m: FloatArray) -> FloatArray:
    """Distance [m] of each point (N, 3) to the polyline through the waypoints (k+1, 3)."""
    a = waypoints_m[:-1][None, :, :]
    d = np.diff(waypoints_m, axis=0)[None, :, :]
    q = points_m[:, None, :]
    t = np.clip(np.sum((q - a) * d, axis=2) / np.maximum(np.sum(d * d, axis=2), 1e-12), 0.0, 1.0)
    return np.asarray(np.min(np.linalg.norm(q - (a + t[..., None] * d), axis=2), axis=1), dtype=float)
