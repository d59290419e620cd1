"""KITTI file formats, read and written exactly as the KITTI devkits do.

Formats (``docs/metrics.md`` section 1, ``docs/conventions.md``):

* **Colour image**: 8-bit, 3-channel PNG; returned as RGB ``(H, W, 3)`` uint8.
* **Flow PNG** (``flow_occ/``, ``flow_noc/``): 16-bit, 3 channels, channel order R, G, B =
  ``U, V, valid`` with ``u = (U - 2^15) / 64`` and ``v = (V - 2^15) / 64`` pixels. OpenCV reads and
  writes BGR, so channel 2 of an OpenCV array is ``U``. Range about +-512 px, resolution 1/64 px.
* **Disparity PNG** (``disp_occ_0/``, ``disp_noc_0/``): 1-channel uint16, ``d = value / 256`` px,
  ``value == 0`` means "no ground truth".
* **Object map** (``obj_map/``): 1-channel uint8, 0 background, > 0 object index.
* **Calibration**: ``calib_cam_to_cam.txt`` (raw and KITTI 2015, keys ``P_rect_02``/``P_rect_03``)
  and odometry ``calib.txt`` (keys ``P0``..``P3``, ``Tr``; KITTI 2012's ``calib/NNNNNN.txt`` has
  ``P0``..``P3`` only); all are ``key: values`` lines.
* **Odometry times** (``sequences/SS/times.txt``): one number per line, seconds.
* **Odometry poses** (``poses/SS.txt``): a line of 12 numbers per frame, the row-major 3x4
  camera-to-world pose of the left camera.

udf extras that KITTI lacks (written by the renderer, read by :mod:`udf_lib.data.datasets`):

* ``depth/NNNNNN_10.npy``: float32 ``(H, W)`` depth in metres (:func:`read_depth_npy`).
* ``pose/NNNNNN.txt``: 16 numbers, the row-major 4x4 ``T12`` mapping camera-1 coordinates to
  camera-2 coordinates (:func:`read_pose_matrix`).

Every writer creates the parent folders and writes atomically (a temporary file in the same
folder, then ``os.replace``), so a crash never leaves a half-written file under the final name.
Never read 16-bit PNGs with Pillow: it silently converts 48-bit RGB to 8 bits.

The package: :mod:`~udf_lib.data.kitti.png` (images, flow, disparity, object maps),
:mod:`~udf_lib.data.kitti.calib` and :mod:`~udf_lib.data.kitti.poses` (poses, depth).
"""
from __future__ import annotations

from .png import (KittiFormatError, read_image, write_image, read_flow_png, write_flow_png,
                  read_disparity_png, write_disparity_png, read_obj_map, write_obj_map)
from .calib import (StereoCalib, check_stereo_calib, read_calib_cam_to_cam, write_calib_cam_to_cam,
                    read_odometry_calib, write_odometry_calib, read_odometry_times)
from .poses import (read_odometry_poses, write_odometry_poses, read_pose_matrix, write_pose_matrix,
                    read_depth_npy, write_depth_npy)

__all__ = [
    "KittiFormatError",
    "StereoCalib",
    "read_image",
    "write_image",
    "read_flow_png",
    "write_flow_png",
    "read_disparity_png",
    "write_disparity_png",
    "read_obj_map",
    "write_obj_map",
    "check_stereo_calib",
    "read_calib_cam_to_cam",
    "write_calib_cam_to_cam",
    "read_odometry_calib",
    "write_odometry_calib",
    "read_odometry_times",
    "read_odometry_poses",
    "write_odometry_poses",
    "read_pose_matrix",
    "write_pose_matrix",
    "read_depth_npy",
    "write_depth_npy",
]
