"""The paper's three networks: PWC-Flow (optical flow), PWC-Disp (stereo disparity) and MotionNet
(ego-motion), each in a ``paper`` size (the original code's, for 832 x 256 on a GPU) and a
``tutorial`` size (for 416 x 128 on a laptop CPU). ``tutorial`` is the default.

>>> from udf_lib.models import PWCFlow, PWCDisp, MotionNet
>>> flows = PWCFlow()(img1, img2)        # 4 x (B, 2, H / 2**s, W / 2**s), pixels of scale s
>>> disps = PWCDisp()(left, right)       # 4 x (B, 2, ...): [left, right] disparity >= 0, pixels
>>> pose = MotionNet()(img1, img2)       # (B, 6): (t, r) of T12; MotionNet().T12(...) -> (B, 4, 4)

Presets (``PWCFlow(preset=...)``, or a config object; keyword overrides change single fields):

* ``paper``: exactly the original's networks. Feature pyramid 16-32-64-96-128-192 channels at
  strides 2..64, decoders at levels 6..2 (128-128-96-64-32), context net at level 2, outputs of
  levels 2..5 upsampled x 4 to scales s0..s3.
* ``tutorial``: width 0.375 (pyramid 6-12-24-36-48, decoders 48-48-36-24-12), five pyramid
  levels (the coarsest is 13 x 4 at 416 x 128, as the paper's at 832 x 256), decoders at levels
  5..2, context net at level 2, outputs x 4 as the original; He initialisation and centred
  features in the cost volume so that it starts learning within a few hundred steps (see
  :mod:`udf_lib.models.config`). MotionNet at half width.

Sizes (parameters; GFLOP per image pair, one forward pass, counted with
``torch.utils.flop_counter.FlopCounterMode``, a multiply-add = 2 FLOP; it includes every product
of the tiled cost volume, 144 dot products per pixel of which 81 are kept (1-D: 16, 9 kept)):

=========  ======  ===============  ========  ==================
network    paper   paper @ 832x256  tutorial  tutorial @ 416x128
=========  ======  ===============  ========  ==================
PWCFlow    5.12 M  41.3 GFLOP       0.62 M    1.67 GFLOP
PWCDisp    8.36 M  73.3 GFLOP       0.92 M    2.63 GFLOP
MotionNet  3.58 M  4.12 GFLOP       0.90 M    0.29 GFLOP
=========  ======  ===============  ========  ==================

Speed on the 2-core development CPU: ``benchmarks/networks.py``.
"""
from .config import MotionNetConfig, PWCConfig, PWCDispConfig, PWCFlowConfig, PRESETS
from .cost_volume import cost_volume, cost_volume_1d, cost_volume_reference
from .motion_net import MotionNet
from .pwc import count_parameters, output_sizes
from .pwc_disp import PWCDisp, disparity_flows, normalised_disparity
from .pwc_flow import PWCFlow
from .networks import TRAINED, Networks, build_networks

__all__ = ["PWCFlow", "PWCDisp", "MotionNet", "PWCConfig", "PWCFlowConfig", "PWCDispConfig",
           "MotionNetConfig", "PRESETS", "cost_volume", "cost_volume_1d", "cost_volume_reference",
           "count_parameters", "output_sizes", "disparity_flows", "normalised_disparity",
           "TRAINED", "Networks", "build_networks"]
