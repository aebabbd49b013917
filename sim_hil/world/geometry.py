"""Static geometry: shapes as a user writes them, and `StaticMap`, their flat array form.

Every shape becomes line segments (walls, box outlines, polygon edges) or solid circles (pillars). A circular
*wall* (a round room) becomes a 64-gon: its chord error is r * (1 - cos(pi / 64)), 1.2 mm per metre of radius.
All queries here are plain numpy and serve as the reference for the fast lidar kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CIRCLE_WALL_SIDES = 64


@dataclass(frozen=True, slots=True)
class Segment:
    a: tuple[float, float]
    b: tuple[float, float]


@dataclass(frozen=True, slots=True)
class Polyline:
    points: tuple[tuple[float, float], ...]


@dataclass(frozen=True, slots=True)
class Polygon:
    """A closed outline; the last point joins the first."""

    points: tuple[tuple[float, float], ...]


@dataclass(frozen=True, slots=True)
class Rectangle:
    center: tuple[float, float]
    size: tuple[float, float]  # (length along `angle`, width), metres
    angle: float = 0.0

    def corners(self) -> tuple[tuple[float, float], ...]:
        c, s = math.cos(self.angle), math.sin(self.angle)
        hx, hy = self.size[0] / 2.0, self.size[1] / 2.0
        out = []
        for dx, dy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)):
            out.append((self.center[0] + c * dx - s * dy, self.center[1] + s * dx + c * dy))
        return tuple(out)


@dataclass(frozen=True, slots=True)
class Circle:
    """A solid pillar, or with `wall=True` a circular wall (a round room) seen from inside and outside."""

    center: tuple[float, float]
    radius: float
    wall: bool = False


Shape = Segment | Polyline | Polygon | Rectangle | Circle


def _closed(points) -> list[tuple[float, float, float, float]]:
    pts = list(points)
    return [(*pts[i], *pts[(i + 1) % len(pts)]) for i in range(len(pts))]


@dataclass(frozen=True, slots=True, eq=False)
class StaticMap:
    """segments (S, 4) as x1, y1, x2, y2 and circles (C, 3) as cx, cy, r; float64, metres."""

    segments: np.ndarray
    circles: np.ndarray

    @staticmethod
    def from_shapes(shapes) -> StaticMap:
        segs: list[tuple[float, float, float, float]] = []
        circles: list[tuple[float, float, float]] = []
        for shape in shapes:
            if isinstance(shape, Segment):
                segs.append((*shape.a, *shape.b))
            elif isinstance(shape, Polyline):
                segs.extend((*shape.points[i], *shape.points[i + 1]) for i in range(len(shape.points) - 1))
            elif isinstance(shape, Polygon):
                segs.extend(_closed(shape.points))
            elif isinstance(shape, Rectangle):
                segs.extend(_closed(shape.corners()))
            elif isinstance(shape, Circle) and shape.wall:
                k = np.arange(CIRCLE_WALL_SIDES) * (2.0 * math.pi / CIRCLE_WALL_SIDES)
                pts = zip(
                    shape.center[0] + shape.radius * np.cos(k),
                    shape.center[1] + shape.radius * np.sin(k),
                    strict=True,
                )
                segs.extend(_closed([(float(x), float(y)) for x, y in pts]))
            elif isinstance(shape, Circle):
                circles.append((*shape.center, shape.radius))
            else:
                raise TypeError(f"not a shape: {shape!r}")
        return StaticMap(
            np.array(segs, dtype=np.float64).reshape(-1, 4),
            np.array(circles, dtype=np.float64).reshape(-1, 3),
        )

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) points -> (N,) distance to the nearest segment or pillar surface (0 inside a pillar)."""
        return static_distance(
            np.asarray(points, dtype=np.float64).reshape(-1, 2), self.segments, self.circles
        )


def segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(N, 2), (S, 4) -> (N, S) Euclidean distance from each point to each segment."""
    a = segments[None, :, 0:2]
    d = segments[None, :, 2:4] - a
    rel = points[:, None, :] - a
    length2 = np.maximum(np.sum(d * d, axis=-1), 1e-18)
    t = np.clip(np.sum(rel * d, axis=-1) / length2, 0.0, 1.0)
    closest = rel - t[..., None] * d
    return np.sqrt(np.sum(closest * closest, axis=-1))


def static_distance(points: np.ndarray, segments: np.ndarray, circles: np.ndarray) -> np.ndarray:
    best = np.full(len(points), np.inf)
    if len(segments):
        best = np.minimum(best, segment_distance(points, segments).min(axis=1))
    if len(circles):
        dc = np.linalg.norm(points[:, None, :] - circles[None, :, 0:2], axis=-1) - circles[None, :, 2]
        best = np.minimum(best, np.maximum(dc, 0.0).min(axis=1))
    return best


def segments_cross(p: np.ndarray, q: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(N, 2), (N, 2), (S, 4) -> (N,) whether the segment p-q crosses or touches any of `segments`."""
    if len(segments) == 0:
        return np.zeros(len(p), dtype=bool)
    a, b = segments[None, :, 0:2], segments[None, :, 2:4]
    r = (q - p)[:, None, :]
    s = b - a
    denom = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    ap = a - p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ap[..., 0] * s[..., 1] - ap[..., 1] * s[..., 0]) / denom
        u = (ap[..., 0] * r[..., 1] - ap[..., 1] * r[..., 0]) / denom
    hit = (denom != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return hit.any(axis=1)


def segment_hits_circles(p: np.ndarray, q: np.ndarray, centers: np.ndarray, radii) -> np.ndarray:
    """(N, 2), (N, 2), (N, C, 2) or (C, 2), radii (C,) or (N, C) -> (N,) whether p-q passes through a
    circle."""
    centers = np.broadcast_to(centers, (len(p), *np.shape(centers)[-2:]))
    if centers.shape[1] == 0:
        return np.zeros(len(p), dtype=bool)
    d = (q - p)[:, None, :]
    rel = centers - p[:, None, :]
    length2 = np.maximum(np.sum(d * d, axis=-1), 1e-18)
    t = np.clip(np.sum(rel * d, axis=-1) / length2, 0.0, 1.0)
    closest = rel - t[..., None] * d
    return (np.sum(closest * closest, axis=-1) < np.square(radii)).any(axis=1)
