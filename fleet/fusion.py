"""Fuse the robots' target estimates (fleet frame) into one constant-velocity track with filterpy's
KalmanFilter.

Each robot that measured the target this cycle (status TRACKING) contributes its state [x, y, vx, vy] as a
measurement with its own covariance as R, first carried forward from its stamp to `now` with the same motion
model. Independent measurements of one state combine in information form,
    R_c = (sum_i R_i^-1)^-1,  z_c = R_c sum_i R_i^-1 z_i,
which is exactly the sequence of their single updates, done as one filterpy update. A robot's OCCLUDED or
LOST
estimate is only its own prediction and is not fused. Measurements whose Mahalanobis distance to the
prediction
exceeds the gate are rejected (a robot that locked onto the wrong person); after `lost_timeout` without an
accepted measurement the track is LOST and the next measurements start it afresh.

The heading of the target frame follows the fused velocity while the target walks (and the velocity is known
well enough to give one) and keeps its last value while it stands still."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from msgs.config import param
from msgs.messages import TargetEstimate, TargetStatus


@dataclass(frozen=True, slots=True)
class FusionConfig:
    accel_std: float = param(0.5, "white-acceleration noise of the constant-velocity model (a walking "
                                  "person)", "m/s^2", lo=1e-3, hi=20.0)
    gate_chi2: float = param(18.47, "Mahalanobis gate on a measurement (chi-square, 4 dof; 18.47 = 99.9%)",
                             lo=1.0)
    lost_timeout: float = param(2.0, "time without an accepted measurement before the track is LOST", "s",
                                lo=0.0, hi=60.0)
    heading_min_speed: float = param(0.15, "fused speed above which the heading follows the velocity", "m/s",
                                     lo=0.0, hi=5.0)


def _transition(dt: float) -> np.ndarray:
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


class TargetFusion:
    """The fleet's target track. `step(estimates, now)` -> the fused estimate at `now`, None before the first
    measurement."""

    def __init__(self, cfg: FusionConfig) -> None:
        self.cfg = cfg
        self.kf: KalmanFilter | None = None
        self.time: float | None = None
        self.last_measured: float | None = None
        self.heading: float | None = None

    def step(self, estimates: Sequence[TargetEstimate], now: float) -> TargetEstimate | None:
        z, R = _measurements(estimates, now, self.cfg)
        if self.lost(now) and len(z):
            self.kf = None
        if self.kf is None:
            if not len(z):
                return None
            self._start(z, R, now)
        else:
            self._predict(now)
            self._update(z, R, now)
        x = self.kf.x[:, 0]
        speed = math.hypot(x[2], x[3])
        # The velocity's direction is a heading only when the speed clears its own uncertainty (~1/3 rad).
        velocity_std = math.sqrt(np.linalg.eigvalsh(self.kf.P[2:, 2:])[-1])
        if speed >= max(self.cfg.heading_min_speed, 3.0 * velocity_std):
            self.heading = math.atan2(x[3], x[2])
        return TargetEstimate(now, float(x[0]), float(x[1]), float(x[2]), float(x[3]),
                              self.kf.P.copy(), self._status(now))

    def lost(self, now: float) -> bool:
        """A track was started, and has gone without a measurement for longer than lost_timeout."""
        return self.kf is not None and self._status(now) is TargetStatus.LOST

    def _status(self, now: float) -> TargetStatus:
        if self.last_measured is None or now - self.last_measured > self.cfg.lost_timeout:
            return TargetStatus.LOST
        return TargetStatus.TRACKING if self.last_measured == now else TargetStatus.OCCLUDED

    def _start(self, z: np.ndarray, R: np.ndarray, now: float) -> None:
        zc, Rc = _combine(z, R)
        self.kf = KalmanFilter(dim_x=4, dim_z=4)
        self.kf.H = np.eye(4)
        self.kf.x = zc.reshape(4, 1)
        self.kf.P = Rc
        self.time = self.last_measured = now

    def _predict(self, now: float) -> None:
        dt = now - self.time
        if dt > 0.0:
            Q = Q_discrete_white_noise(2, dt, self.cfg.accel_std ** 2, block_size=2, order_by_dim=False)
            self.kf.predict(F=_transition(dt), Q=Q)
            self.time = now

    def _update(self, z: np.ndarray, R: np.ndarray, now: float) -> None:
        if not len(z):
            return
        y = z - self.kf.x[:, 0]
        S = self.kf.P + R
        d2 = np.einsum("ni,ni->n", y, np.linalg.solve(S, y[..., None])[..., 0])
        ok = d2 <= self.cfg.gate_chi2
        if not ok.any():
            return
        zc, Rc = _combine(z[ok], R[ok])
        self.kf.update(zc.reshape(4, 1), R=Rc)
        self.last_measured = now


def _measurements(estimates: Sequence[TargetEstimate], now: float,
                  cfg: FusionConfig) -> tuple[np.ndarray, np.ndarray]:
    """(M, 4) states and (M, 4, 4) covariances of the usable TRACKING estimates, carried to `now`. All of
    them at once, as stacks: numpy's stacked matmul and eigvalsh give each estimate the numbers it would get
    alone, without a filterpy call and a handful of small arrays per robot."""
    use = [(e, np.asarray(e.covariance, dtype=np.float64)) for e in estimates
           if e is not None and e.status is TargetStatus.TRACKING and e.frame_id == "fleet"]
    use = [(e, R) for e, R in use if R.shape == (4, 4)]
    if not use:
        return np.zeros((0, 4)), np.zeros((0, 4, 4))
    z = np.array([[e.x, e.y, e.vx, e.vy] for e, _ in use], dtype=np.float64)
    R = np.array([R for _, R in use])
    finite = np.isfinite(z).all(axis=1) & np.isfinite(R).all(axis=(1, 2))
    stamps = [e.stamp for (e, _), ok in zip(use, finite, strict=True) if ok]
    z, R = z[finite], R[finite]
    R = 0.5 * (R + R.transpose(0, 2, 1))
    positive = np.linalg.eigvalsh(R)[:, 0] > 0.0
    z, R = z[positive], R[positive]
    dt = [max(0.0, now - s) for s, ok in zip(stamps, positive, strict=True) if ok]
    F = np.tile(np.eye(4), (len(dt), 1, 1))
    F[:, 0, 2] = F[:, 1, 3] = dt
    Q = _white_noise(dt, cfg.accel_std ** 2)
    return (F @ z[..., None])[..., 0], F @ R @ F.transpose(0, 2, 1) + Q


def _white_noise(dt: list[float], var: float) -> np.ndarray:
    """(len(dt), 4, 4) filterpy's Q_discrete_white_noise(2, dt, var, block_size=2, order_by_dim=False) for
    each dt, with its arithmetic (zero for dt = 0)."""
    Q = np.zeros((len(dt), 4, 4))
    if dt:
        q = np.array([((.25 * d ** 4) * var, (.5 * d ** 3) * var, (d ** 2) * var) for d in dt])
        Q[:, [0, 1], [0, 1]] = q[:, :1]
        Q[:, [0, 1, 2, 3], [2, 3, 0, 1]] = q[:, 1:2]
        Q[:, [2, 3], [2, 3]] = q[:, 2:]
    return Q


def _combine(z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    info = np.linalg.inv(R)
    Rc = np.linalg.inv(info.sum(axis=0))
    zc = Rc @ np.einsum("nij,nj->i", info, z)
    return zc, 0.5 * (Rc + Rc.T)
