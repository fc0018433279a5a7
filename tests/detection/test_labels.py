"""Main/ghost labels and path assignment rules on hand-made spot lists."""
from __future__ import annotations

import numpy as np

from simulator.detection import DetectionParams, ExpectedLayout, ExpectedSpot
from simulator.detection.labels import assign_labels

LAYOUT = ExpectedLayout((ExpectedSpot("front", 500.0, 800.0, 0.035), ExpectedSpot("rear", 549.0, 800.0, 0.032),
                         ExpectedSpot("ghost2", 598.0, 800.0, 3.9e-5)))


def test_layout_cut_lies_between_main_and_ghost_power_ratios():
    cut = LAYOUT.ghost_flux_ratio
    assert 3.9e-5 / 0.035 < cut < 0.032 / 0.035


def test_without_layout_the_brighter_main_is_front_and_faint_spots_are_ghosts():
    xy = np.array([[10.0, 10.0], [60.0, 10.0], [110.0, 10.0]])
    labels, paths = assign_labels(xy, np.array([100.0, 95.0, 5.0]), DetectionParams())
    assert labels == ["main", "main", "ghost"] and paths == ["front", "rear", None]


def test_paths_follow_the_layout_vector_under_a_common_shift():
    shift = np.array([-9.0, 6.0])
    xy = np.array([[549.0, 800.0], [500.0, 800.0], [598.0, 800.0]]) + shift
    labels, paths = assign_labels(xy, np.array([100.0, 90.0, 0.2]), DetectionParams(layout=LAYOUT))
    assert labels == ["main", "main", "ghost"] and paths == ["rear", "front", "ghost2"]


def test_at_most_two_mains_and_unmatched_ghosts_have_no_path():
    xy = np.array([[500.0, 800.0], [549.0, 800.0], [300.0, 300.0], [700.0, 100.0]])
    labels, paths = assign_labels(xy, np.array([100.0, 99.0, 98.0, 0.1]), DetectionParams(layout=LAYOUT))
    assert labels == ["main", "main", "ghost", "ghost"] and paths == ["front", "rear", None, None]
