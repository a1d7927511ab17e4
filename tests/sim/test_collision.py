"""Oriented-rectangle collision tests (separating axes): heading matters."""

import numpy as np

from levelk_sumo.sim.collision import collisions_with, overlapping_pairs, rectangles_overlap, touching_pairs

L, W = 4.0, 1.8


def overlap(a, b):
    return bool(rectangles_overlap(*(np.array([v]) for v in a), *(np.array([v]) for v in b), L, W)[0])


def test_axis_aligned_cases():
    assert overlap((0, 0, 0), (3.9, 0, 0))  # bumpers overlap by 0.1 m
    assert not overlap((0, 0, 0), (4.1, 0, 0))
    assert overlap((0, 0, 0), (0, 1.7, 0))
    assert not overlap((0, 0, 0), (0, 1.9, 0))


def test_rotation_matters():
    # side by side 1.95 m apart: aligned cars miss, a car turned 0.5 rad reaches over
    assert not overlap((0, 0, 0), (0, 1.95, 0))
    assert overlap((0, 0, 0), (0, 1.95, 0.5))
    # nose to nose with a 0.3 m gap: turning one 90 degrees pulls its corners back
    assert not overlap((0, 0, 0), (4.3, 0, 0))
    assert not overlap((0, 0, 0), (3.2, 0, np.pi / 2))  # its half-length along x is now 0.9 m
    assert overlap((0, 0, 0), (2.8, 0, np.pi / 2))


def test_corner_case_separated_only_on_rotated_axis():
    # a 45-degree car whose bounding box overlaps but whose body does not
    assert not overlap((0, 0, 0), (3.9, 2.6, np.pi / 4))


def test_vectorised_helpers():
    x = np.array([0.0, 3.5, 10.0, 0.0])
    y = np.array([0.0, 0.0, 0.0, 3.0])
    h = np.zeros(4)
    np.testing.assert_array_equal(collisions_with(0, x, y, h, L, W), [1])
    np.testing.assert_array_equal(overlapping_pairs(x, y, h, L, W), [[0, 1]])


def test_touching_pairs_is_overlapping_pairs_without_the_skipped_car():
    rng = np.random.default_rng(3)
    x, y, h = rng.uniform(0, 40, 52), rng.uniform(0, 6, 52), rng.uniform(-0.4, 0.4, 52)
    every = overlapping_pairs(x, y, h, L, W)
    assert len(every) > 10
    np.testing.assert_array_equal(touching_pairs(x, y, h, L, W, -1), every)
    skip = int(every[0, 0])
    np.testing.assert_array_equal(touching_pairs(x, y, h, L, W, skip), every[(every != skip).all(axis=1)])
    assert touching_pairs(np.array([0.0, 10.0]), np.zeros(2), np.zeros(2), L, W, -1).shape == (0, 2)
