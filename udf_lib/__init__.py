"""udf: UnDepthflow (Wang et al., AAAI 2019) rebuilt piece by piece for teaching.

Modules follow the paper's data flow (see ``docs/layout.md``): ``geometry`` and
``warp`` (Eq. 1, 2, 5), ``viz``, ``data`` (KITTI formats, the synthetic world, datasets),
``models`` (PWC-Flow, PWC-Disp, MotionNet), ``alignment`` (Eq. 3-4), ``consistency`` (M1),
``losses``, ``metrics``, ``train``, ``evaluate``, ``cli``.
"""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("udf_lib")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"
