"""Scan segmentation: consecutive valid beams form one cluster until the range jumps or the points part.

Two neighbouring returns belong together when |r_i - r_{i+1}| <= jump_abs + jump_rel * min(r_i, r_{i+1}) and
their Euclidean distance is <= max_gap (the classic 'jump distance' segmentation, e.g. Premebida & Nunes
2005).
A gap of missing returns (inf) also splits. With a full 360-degree scan the last and first beams are
neighbours.

`segment` returns the clusters as `Clusters`: a sequence of `Cluster` whose fields are also held as arrays,
one row per cluster, and whose points are one array in cluster order; a `Cluster` object is made only when
asked for (the tracker reads the arrays, and a scan has tens of clusters).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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


class Clusters(Sequence[Cluster]):
    """Clusters in beam order: cluster k owns points[starts[k]:starts[k] + counts[k]]; centroids (K, 2),
    widths, extents (K,), first_beams, last_beams (K,) as in `Cluster`."""

    __slots__ = ("points", "starts", "counts", "centroids", "widths", "extents", "first_beams", "last_beams")

    def __init__(
        self,
        points: np.ndarray,
        counts: np.ndarray,
        centroids: np.ndarray,
        widths: np.ndarray,
        extents: np.ndarray,
        first_beams: np.ndarray,
        last_beams: np.ndarray,
    ) -> None:
        self.points, self.counts = points, counts
        self.starts = np.cumsum(counts) - counts
        self.centroids, self.widths, self.extents = centroids, widths, extents
        self.first_beams, self.last_beams = first_beams, last_beams

    @staticmethod
    def of(clusters: Sequence[Cluster]) -> Clusters:
        """The arrays of any sequence of clusters (a `Clusters` is returned as it is)."""
        if isinstance(clusters, Clusters):
            return clusters
        ks = list(clusters)
        return Clusters(
            np.concatenate([k.points for k in ks]).reshape(-1, 2) if ks else np.zeros((0, 2)),
            np.array([len(k.points) for k in ks], dtype=np.int64),
            np.array([k.centroid for k in ks], dtype=np.float64).reshape(-1, 2),
            np.array([k.width for k in ks], dtype=np.float64),
            np.array([k.extent for k in ks], dtype=np.float64),
            np.array([k.first_beam for k in ks], dtype=np.int64),
            np.array([k.last_beam for k in ks], dtype=np.int64),
        )

    def __len__(self) -> int:
        return len(self.counts)

    def _one(self, k: int) -> Cluster:
        s = int(self.starts[k])
        return Cluster(
            self.points[s : s + int(self.counts[k])],
            self.centroids[k],
            float(self.widths[k]),
            int(self.first_beams[k]),
            int(self.last_beams[k]),
            float(self.extents[k]),
        )

    def __getitem__(self, k):  # int -> Cluster, slice -> list[Cluster]
        if isinstance(k, slice):
            return [self._one(i) for i in range(*k.indices(len(self)))]
        if not -len(self) <= k < len(self):
            raise IndexError(k)
        return self._one(k % len(self))


def segment(
    ranges: np.ndarray, points: np.ndarray, angle_increment: float, cfg: ClusterConfig
) -> Clusters:
    """ranges (N,) raw (inf = no return), points (N, 2) the beams as points in any frame (rows of invalid
    beams
    are ignored). Returns clusters in beam order (a cluster across a full circle's seam comes last)."""
    r = np.asarray(ranges, dtype=np.float64)
    n = r.size
    ok = np.isfinite(r)
    if not ok.any():
        return Clusters.of([])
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
        k = 0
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
    size = order.size
    # in beam order, a cluster across the seam last: the walk (beams k..n-1, then 0..k-1) turned to start at
    # its first cluster that begins before beam k, instead of sorting the clusters and gathering their points
    m = int(np.count_nonzero(order[starts] >= k))
    if 0 < m < len(starts):
        turn = int(starts[m])
        order = np.concatenate((order[turn:], order[:turn]))
        starts = np.concatenate((starts[m:] - turn, starts[:m] + (size - turn)))
    ends = np.empty_like(starts)
    ends[:-1] = starts[1:] - 1
    ends[-1] = size - 1
    counts = ends - starts + 1
    pts = points[order]
    sums = np.add.reduceat(pts, starts, axis=0)
    chord = pts[ends] - pts[starts]
    widths = np.hypot(chord[:, 0], chord[:, 1])
    centroids = sums / counts[:, None]
    off = pts - np.repeat(centroids, counts, axis=0)
    extents = np.maximum.reduceat(np.hypot(off[:, 0], off[:, 1]), starts)
    return Clusters(pts, counts, centroids, widths, extents, order[starts], order[ends])
