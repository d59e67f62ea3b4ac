"""The trivial baseline: one box per cluster of moving points."""

import numpy as np

from kpbev_train.baseline import frame_boxes


def test_one_box_per_moving_cluster():
    pts = np.array([
        [10.0, 0.0, 2.0, 40.0], [11.0, 0.5, 2.5, 40.0],  # a moving cluster
        [30.0, 5.0, -1.0, 40.0],  # a second one
        [20.0, 0.0, 0.0, 40.0],  # static: ignored
        [-5.0, 0.0, 3.0, 40.0],  # outside the grid
    ], np.float32)
    boxes = frame_boxes(pts)
    assert len(boxes) == 2
    assert np.allclose(boxes[0][:2], (10.5, 0.25)) and boxes[0][2] > boxes[1][2]
