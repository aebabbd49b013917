"""Scan segmentation: consecutive valid beams form one cluster until the range jumps or the points part.

Two neighbouring returns belong together when |r_i - r_{i+1}| <= jump_abs + jump_rel * min(r_i, r_{i+1}) and
their Euclidean distance is <= max_gap (the classic 'jump distance' segmentation, e.g. Premebida & Nunes
2005).
A gap of missing returns (inf) also splits. With a full 360-degree scan the last and first beams are
neighbours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from msgs.config import param


@dataclass(frozen=True)
class ClusterConfig:
    jump_abs: float = param(0.15, "range jump that always splits", "m", lo=0.0, hi=5.0)
    jump_rel: float = param(0.05, "extra allowed range jump per metre of range", lo=0.0, hi=1.0)
    max_gap: float = param(
        0.2, "largest distance between neighbouring points of one cluster", "m", lo=0.01, hi=5.0
    )


@dataclass(frozen=True, slots=True)
class Cluster:
    points: np.ndarray  # (n, 2) in the frame the points were given in
    centroid: np.ndarray  # (2,)
    width: float  # metres, distance between the two end points (chord)
    first_beam: int
    last_beam: int  # inclusive, modulo the beam count for a wrapped cluster
    extent: float = math.inf  # metres, largest distance of a point from the centroid (inf: not computed)


def segment(
    ranges: np.ndarray, points: np.ndarray, angle_increment: float, cfg: ClusterConfig
) -> list[Cluster]:
    """ranges (N,) raw (inf = no return), points (N, 2) the beams as points in any frame (rows of invalid
    beams
    are ignored). Returns clusters in beam order (a cluster across a full circle's seam comes last)."""
    r = np.asarray(ranges, dtype=np.float64)
    n = r.size
    ok = np.isfinite(r)
    if not ok.any():
        return []
    full_circle = abs(angle_increment * n) >= 2.0 * math.pi - 1e-6
    r_next = np.concatenate((r[1:], r[:1]))
    step = np.concatenate((points[1:], points[:1])) - points
    with np.errstate(invalid="ignore"):
        jump = np.abs(r - r_next) <= cfg.jump_abs + cfg.jump_rel * np.minimum(r, r_next)
        gap = np.hypot(step[:, 0], step[:, 1]) <= cfg.max_gap
    joined = ok & np.isfinite(r_next) & jump & gap  # joined[i]: beam i and beam i+1 are one cluster
    if not full_circle:
        joined[-1] = False
    if joined.all():
        order = np.arange(n)
        new = np.zeros(n, dtype=bool)
        new[0] = True
    else:
        # walk the beams starting at one that begins a cluster, so no cluster straddles the array's end
        k = int(np.flatnonzero(~joined)[0]) + 1 if full_circle else 0
        order = np.concatenate((np.arange(k, n), np.arange(k)))
        new = np.concatenate(([True], ~joined[order[:-1]]))
    keep = ok[order]
    order, new = order[keep], new[keep]
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], order.size) - 1
    pts = points[order]
    sums = np.add.reduceat(pts, starts, axis=0)
    counts = np.diff(np.append(starts, order.size))
    chord = pts[ends] - pts[starts]
    widths = np.hypot(chord[:, 0], chord[:, 1])
    centroids = sums / counts[:, None]
    off = pts - np.repeat(centroids, counts, axis=0)
    extents = np.maximum.reduceat(np.hypot(off[:, 0], off[:, 1]), starts)
    # one bulk conversion to Python numbers per field: a scan has tens of clusters
    clusters = [
        Cluster(pts[s : e + 1], centroid, width, first, last, extent)
        for s, e, centroid, width, first, last, extent in zip(
            starts.tolist(),
            ends.tolist(),
            centroids,
            widths.tolist(),
            order[starts].tolist(),
            order[ends].tolist(),
            extents.tolist(),
            strict=True,
        )
    ]
    return sorted(clusters, key=lambda c: c.first_beam)
