"""The runs of a sweep side by side (udf_lib.widgets.sweep): each run's flow titled with its
end-point error on the valid pixels."""
from __future__ import annotations

import numpy as np

from udf_lib.widgets.sweep import sweep_flow_figure


def test_each_run_is_titled_with_its_error_on_the_valid_pixels():
    gt = np.zeros((4, 6, 2), np.float32)
    gt[..., 0] = 3.0
    valid = np.zeros((4, 6), bool)
    valid[:2] = True
    off = gt.copy()
    off[:1, :, 1] = 4.0     # 4 px wrong on half of the valid pixels: EPE 2 px there
    off[2:] = 100.0         # wrong only where there is no ground truth: not counted
    pair = {"L1": np.zeros((4, 6, 3)), "ground truth": gt, "valid": valid,
            "exact": gt.copy(), "half wrong": off}
    fig = sweep_flow_figure(pair)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["$L_1$", "ground truth", "exact\nEPE 0.00 px", "half wrong\nEPE 2.00 px"]
