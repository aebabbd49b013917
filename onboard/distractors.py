"""Distractors: the target-sized objects seen around the target that are not the target (pedestrians, other
robots), each with its own constant-velocity Kalman track, so that the target tracker can tell which object a
candidate belongs to.

The filter is the target's (same F, Q, R: a white-noise-acceleration model), vectorised over the N tracks in
plain numpy instead of N filterpy objects: the onboard cycle has 2 ms for everything, and with 2-D position
measurements the update is a closed-form 2 x 2 inverse. A track remembers whether it was ever seen in the
same scan as the target (`coexisted`): such an object is certainly not the target, whatever it does later.
For the re-acquisition of a hidden target it also remembers whether it was first seen inside the target's
gate (`born_in_gate`: it appeared where the target was expected, as the target coming out from behind a wall
does, instead of walking in from elsewhere) and how its shape fitted the target's (`shape`: scans whose
strict shape check passed minus scans whose failed; a robot of the formation, 5 cm smaller, scores below 0).

Shapes: x (N, 4) as [x, y, vx, vy], P (N, 4, 4); candidates (M, 2).
"""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise


def _inv2(s: np.ndarray) -> np.ndarray:
    """(..., 2, 2) symmetric positive definite -> inverse, closed form."""
    a, b, d = s[..., 0, 0], s[..., 0, 1], s[..., 1, 1]
    det = a * d - b * b
    out = np.empty_like(s)
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = d, -b, -b, a
    return out / det[..., None, None]


class Distractors:
    def __init__(self, measurement_std: float, accel_std: float, init_speed_std: float, timeout: float):
        self.r = np.eye(2) * measurement_std**2
        self.p0 = np.diag([measurement_std**2] * 2 + [init_speed_std**2] * 2)
        self.accel_var = accel_std**2
        self.timeout = timeout
        self._q_memo: dict[float, np.ndarray] = {}
        self.clear()

    def clear(self) -> None:
        self.x = np.zeros((0, 4))
        self.P = np.zeros((0, 4, 4))
        self.seen = np.zeros(0)
        self.coexisted = np.zeros(0, dtype=bool)
        self.born_in_gate = np.zeros(0, dtype=bool)
        self.shape = np.zeros(0, dtype=np.int64)
        self.t = -np.inf

    def __len__(self) -> int:
        return len(self.x)

    def predict(self, stamp: float) -> None:
        dt = stamp - self.t
        if len(self.x) and dt > 0:
            f = np.eye(4)
            f[0, 2] = f[1, 3] = dt
            q = self._q_memo.get(dt)
            if q is None:  # memoised: a scan period repeats every cycle
                if len(self._q_memo) > 64:
                    self._q_memo.clear()
                q = self._q_memo[dt] = Q_discrete_white_noise(
                    2, dt, self.accel_var, block_size=2, order_by_dim=False
                )
            self.x = self.x @ f.T
            self.P = f @ self.P @ f.T + q
        self.t = max(self.t, stamp)

    def mahalanobis2(self, cands: np.ndarray) -> np.ndarray:
        """(N, M) d^2 of each candidate from each track's predicted position."""
        y = cands[None, :, :] - self.x[:, None, :2]
        s_inv = _inv2(self.P[:, :2, :2] + self.r)
        return np.einsum("nmi,nij,nmj->nm", y, s_inv, y)

    def gated(self, cands: np.ndarray, chi2: float, reach: float) -> np.ndarray:
        """`mahalanobis2`, inf where a candidate lies beyond the chi-square gate `chi2` of a track or farther
        than `reach` from its prediction (a track unseen for seconds has a gate metres wide)."""
        d2 = self.mahalanobis2(cands)
        gap = cands[None, :, :] - self.x[:, None, :2]
        d2[(d2 > chi2) | (np.hypot(gap[..., 0], gap[..., 1]) > reach)] = np.inf
        return d2

    def log_det(self) -> np.ndarray:
        """(N,) ln det S of each track's innovation covariance S = P_xy + R."""
        s = self.P[:, :2, :2] + self.r
        return np.log(s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0])

    def update(
        self,
        tracks: np.ndarray,
        z: np.ndarray,
        stamp: float,
        with_target: bool,
        shape_ok: np.ndarray | None = None,
    ) -> None:
        """Tracks (k,) take the measurements z (k, 2); `with_target`: the target was measured in this scan;
        `shape_ok` (k,): whether each measurement passed the strict shape check (None: not checked)."""
        if not len(tracks):
            return
        p = self.P[tracks]
        k_gain = p[:, :, :2] @ _inv2(p[:, :2, :2] + self.r)  # (k, 4, 2) = P H^T S^-1
        self.x[tracks] += np.einsum("kij,kj->ki", k_gain, z - self.x[tracks, :2])
        p = p - k_gain @ p[:, :2, :]  # (I - K H) P
        self.P[tracks] = 0.5 * (p + p.transpose(0, 2, 1))
        self.seen[tracks] = stamp
        self.coexisted[tracks] |= with_target
        if shape_ok is not None:
            self.shape[tracks] += np.where(shape_ok, 1, -1)

    def spawn(
        self,
        z: np.ndarray,
        stamp: float,
        with_target: bool,
        in_gate: np.ndarray | None = None,
        shape_ok: np.ndarray | None = None,
    ) -> None:
        """New tracks on the measurements z (n, 2); `in_gate` (n,): inside the hidden target's gate;
        `shape_ok` (n,) as for `update`."""
        n = len(z)
        if not n:
            return
        self.x = np.concatenate([self.x, np.column_stack([z, np.zeros((n, 2))])])
        self.P = np.concatenate([self.P, np.broadcast_to(self.p0, (n, 4, 4))])
        self.seen = np.concatenate([self.seen, np.full(n, stamp)])
        self.coexisted = np.concatenate([self.coexisted, np.full(n, with_target)])
        born = np.zeros(n, dtype=bool) if in_gate is None else np.asarray(in_gate, dtype=bool)
        self.born_in_gate = np.concatenate([self.born_in_gate, born])
        score = np.zeros(n, dtype=np.int64) if shape_ok is None else np.where(shape_ok, 1, -1)
        self.shape = np.concatenate([self.shape, score])

    def prune(self, stamp: float, keep: np.ndarray | None = None) -> None:
        """Forget tracks unseen for longer than the timeout, and those where `keep` (N,) is False."""
        alive = stamp - self.seen <= self.timeout
        if keep is not None:
            alive &= keep
        if alive.all():
            return
        self.x, self.P = self.x[alive], self.P[alive]
        self.seen, self.coexisted = self.seen[alive], self.coexisted[alive]
        self.born_in_gate, self.shape = self.born_in_gate[alive], self.shape[alive]
