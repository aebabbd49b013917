import math

import numpy as np
import pytest

from onboard.clusters import ClusterConfig, segment


def polar(r):
    a = -math.pi + np.arange(r.size) * 2 * math.pi / r.size
    with np.errstate(invalid="ignore"):  # inf * cos(pi/2) for the beams without a return
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def test_range_jump_splits_a_person_in_front_of_a_wall():
    r = np.full(360, np.inf)
    r[170:200] = 4.0  # a wall segment
    r[180:186] = 2.0  # a person in front of it
    clusters = segment(r, polar(r), 2 * math.pi / 360, ClusterConfig())
    assert [(c.first_beam, c.last_beam) for c in clusters] == [(170, 179), (180, 185), (186, 199)]
    person = clusters[1]
    assert np.hypot(*person.centroid) == pytest.approx(2.0, abs=0.01)


def test_missing_returns_split_and_the_seam_of_a_full_circle_joins():
    r = np.full(360, np.inf)
    r[:3] = 1.0
    r[357:] = 1.0  # one object straddling the -pi/+pi seam
    r[100:110] = 3.0
    clusters = segment(r, polar(r), 2 * math.pi / 360, ClusterConfig())
    assert len(clusters) == 2
    seam = [c for c in clusters if len(c.points) == 6]
    assert len(seam) == 1 and (seam[0].first_beam, seam[0].last_beam) == (357, 2)


def test_a_sector_scan_does_not_join_its_two_edges():
    r = np.full(100, 1.0)
    a = np.linspace(-1.0, 1.0, 100)
    pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    r2 = r.copy()
    r2[50] = np.inf
    clusters = segment(r2, pts, a[1] - a[0], ClusterConfig())
    assert [(c.first_beam, c.last_beam) for c in clusters] == [(0, 49), (51, 99)]


def test_extent_is_the_farthest_point_from_the_centroid_so_a_distance_bound_holds():
    r = np.full(360, np.inf)
    r[170:200] = 4.0
    r[180:186] = 2.0
    r[:3] = 1.0
    r[357:] = 1.0  # across the seam too
    clusters = segment(r, polar(r), 2 * math.pi / 360, ClusterConfig())
    probe = np.array([0.5, -3.0])
    for c in clusters:
        assert c.extent == pytest.approx(np.hypot(*(c.points - c.centroid).T).max(), abs=1e-12)
        # what the tracker relies on to skip clusters without looking at their points
        assert np.hypot(*(c.points - probe).T).min() >= np.hypot(*(c.centroid - probe)) - c.extent - 1e-12
