"""Ray casting against segments and circles.

`cast_rays` is the plain numpy reference: every ray against every primitive, easy to check by eye; the
analytic tests run against it and against the fast kernel. `scan_batch` is the fast path for B worlds x R
lidars: numba, because the brute force costs ~6 M ray-primitive tests per batch step (64 worlds x 3 robots x
360 beams x ~80 primitives) and runs at a few steps per second in numpy. The kernel culls in two ways: a
primitive farther than the range is skipped, and a primitive only tests the beams inside the angular interval
it covers as seen from the sensor (a 1 m box 5 m away covers ~12 of 360 beams), which cuts the work by about
20x.
"""

from __future__ import annotations

import math

import numba
import numpy as np

TWO_PI = 2.0 * math.pi


def cast_rays(
    origins: np.ndarray, angles: np.ndarray, segments: np.ndarray, circles: np.ndarray, range_max: float
) -> np.ndarray:
    """Distance along each ray to the first hit, inf when nothing is hit within `range_max`.

    origins (N, 2), angles (N,) in the world frame, segments (S, 4), circles (C, 3) as cx, cy, r.
    A ray whose origin lies inside a circle ignores that circle (a body does not see itself).
    """
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
    u = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    best = np.full(len(o), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if len(segments):
            a = segments[None, :, 0:2]
            e = segments[None, :, 2:4] - a
            ao = a - o[:, None, :]
            uu = u[:, None, :]
            den = uu[..., 0] * e[..., 1] - uu[..., 1] * e[..., 0]
            t = (ao[..., 0] * e[..., 1] - ao[..., 1] * e[..., 0]) / den
            s = (ao[..., 0] * uu[..., 1] - ao[..., 1] * uu[..., 0]) / den
            ok = (den != 0) & (t > 0) & (s >= 0) & (s <= 1)
            best = np.minimum(best, np.where(ok, t, np.inf).min(axis=1))
        if len(circles):
            rel = circles[None, :, 0:2] - o[:, None, :]
            r2 = circles[None, :, 2] ** 2
            d2 = np.sum(rel * rel, axis=-1)
            b = np.sum(rel * u[:, None, :], axis=-1)
            disc = b * b - (d2 - r2)
            t = b - np.sqrt(disc)
            ok = (d2 > r2) & (disc >= 0) & (t > 0)
            best = np.minimum(best, np.where(ok, t, np.inf).min(axis=1))
    best[best > range_max] = np.inf
    return best


@numba.njit(cache=True, error_model="numpy")
def _beam_span(rel_start, span, inc, beams):
    """First and last beam index (inclusive) with angle offset in [rel_start, rel_start + span]."""
    k0 = int(math.ceil(rel_start / inc - 1e-9))
    k1 = int(math.floor((rel_start + span) / inc + 1e-9))
    return max(k0, 0), min(k1, beams - 1)


@numba.njit(cache=True, error_model="numpy")
def _scan_one(
    sx, sy, cos_b, sin_b, segs, nseg, circ, ncirc, owner, self_id, amin, inc, heading, beams, range_max, out
):
    for j in range(nseg):
        x1 = segs[j, 0] - sx
        y1 = segs[j, 1] - sy
        ex = segs[j, 2] - segs[j, 0]
        ey = segs[j, 3] - segs[j, 1]
        len2 = ex * ex + ey * ey
        if len2 <= 0.0:
            continue
        t = -(x1 * ex + y1 * ey) / len2
        t = min(max(t, 0.0), 1.0)
        cx = x1 + t * ex
        cy = y1 + t * ey
        if cx * cx + cy * cy > range_max * range_max:
            continue
        a1 = math.atan2(y1, x1)
        a2 = math.atan2(y1 + ey, x1 + ex)
        delta = (a2 - a1 + math.pi) % TWO_PI - math.pi
        start = a1 if delta >= 0.0 else a2
        span = abs(delta)
        rel = (start - heading - amin) % TWO_PI
        num = x1 * ey - y1 * ex
        for shift in (0.0, -TWO_PI):
            k0, k1 = _beam_span(rel + shift, span, inc, beams)
            # Branch-free (a miss is +inf; den == 0 divides to inf or nan and is masked).
            for k in range(k0, k1 + 1):
                ux = cos_b[k]
                uy = sin_b[k]
                den = ux * ey - uy * ex
                tr = num / den
                s = (x1 * uy - y1 * ux) / den
                hit = (den != 0.0) & (tr > 0.0) & (s >= -1e-12) & (s <= 1.0 + 1e-12)
                tr = tr if hit else np.inf
                out[k] = tr if tr < out[k] else out[k]
    for j in range(ncirc):
        r = circ[j, 2]
        if r <= 0.0 or owner[j] == self_id:
            continue
        dx = circ[j, 0] - sx
        dy = circ[j, 1] - sy
        d2 = dx * dx + dy * dy
        if d2 <= r * r:
            continue
        d = math.sqrt(d2)
        if d - r > range_max:
            continue
        half = math.asin(r / d)
        rel = (math.atan2(dy, dx) - half - heading - amin) % TWO_PI
        c = d2 - r * r
        for shift in (0.0, -TWO_PI):
            k0, k1 = _beam_span(rel + shift, 2.0 * half, inc, beams)
            for k in range(k0, k1 + 1):
                b = dx * cos_b[k] + dy * sin_b[k]
                disc = b * b - c
                tr = b - math.sqrt(max(disc, 0.0))
                tr = tr if (disc >= 0.0) & (tr > 0.0) else np.inf
                out[k] = tr if tr < out[k] else out[k]


@numba.njit(cache=True, error_model="numpy")
def _scan_batch(poses, segs, nseg, circ, ncirc, owner, amin, inc, beams, range_max, out):
    n_worlds, n_robots = poses.shape[0], poses.shape[1]
    cos_b = np.empty(beams)
    sin_b = np.empty(beams)
    buf = np.empty(beams)
    for b in range(n_worlds):
        for i in range(n_robots):
            sx, sy, th = poses[b, i, 0], poses[b, i, 1], poses[b, i, 2]
            for k in range(beams):
                a = th + amin + k * inc
                cos_b[k] = math.cos(a)
                sin_b[k] = math.sin(a)
                buf[k] = np.inf
            _scan_one(
                sx,
                sy,
                cos_b,
                sin_b,
                segs[b],
                nseg[b],
                circ[b],
                ncirc[b],
                owner[b],
                i,
                amin,
                inc,
                th,
                beams,
                range_max,
                buf,
            )
            for k in range(beams):
                out[b, i, k] = buf[k] if buf[k] <= range_max else np.inf


def scan_batch(
    sensor_poses: np.ndarray,
    segments: np.ndarray,
    n_segments: np.ndarray,
    circles: np.ndarray,
    n_circles: np.ndarray,
    owner: np.ndarray,
    angle_min: float,
    angle_increment: float,
    beams: int,
    range_max: float,
) -> np.ndarray:
    """Noise-free ranges (B, R, beams) float32, inf = no return.

    sensor_poses (B, R, 3) in the world frame; segments (B, S, 4) of which the first n_segments[b] are real;
    circles (B, C, 3) of which the first n_circles[b] are real (r <= 0 means absent); owner (B, C): the robot
    index whose body a circle is (that robot's lidar ignores it), -1 for everything else.
    """
    out = np.empty((sensor_poses.shape[0], sensor_poses.shape[1], beams), dtype=np.float32)
    _scan_batch(
        np.ascontiguousarray(sensor_poses, dtype=np.float64),
        np.ascontiguousarray(segments, dtype=np.float64),
        np.ascontiguousarray(n_segments, dtype=np.int64),
        np.ascontiguousarray(circles, dtype=np.float64),
        np.ascontiguousarray(n_circles, dtype=np.int64),
        np.ascontiguousarray(owner, dtype=np.int64),
        float(angle_min),
        float(angle_increment),
        int(beams),
        float(range_max),
        out,
    )
    return out
