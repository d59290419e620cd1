"""torch Datasets over folders in KITTI layouts, rendered by udf or downloaded from KITTI.

Layouts (``DATE`` like ``2011_09_26``, ``NNNN`` a drive number, frame names are numbers):

* **raw** (training, :class:`RawPairs`; the paper's split without the KITTI 2015 drives:
  ``split="paper"``, :mod:`udf_lib.data.splits`)::

      ROOT/DATE/calib_cam_to_cam.txt
      ROOT/DATE/DATE_drive_NNNN_sync/image_02/data/0000000000.png   left colour camera
      ROOT/DATE/DATE_drive_NNNN_sync/image_03/data/0000000000.png   right colour camera

* **kitti2015** (evaluation, :class:`Kitti2015Eval`); frame ``id`` = ``000000`` .. ::

      ROOT/image_2/id_10.png, id_11.png       left images at t and t+1
      ROOT/image_3/id_10.png, id_11.png       right images
      ROOT/disp_occ_0/id_10.png, disp_noc_0/  disparity ground truth of frame 10 (16-bit)
      ROOT/flow_occ/id_10.png, flow_noc/      flow ground truth 10 -> 11 (16-bit)
      ROOT/calib_cam_to_cam/id.txt
      ROOT/obj_map/id_10.png                  optional (KITTI 2012 has none)
      ROOT/depth/id_10.npy                    optional udf extra: float32 depth (m) of frame 10
      ROOT/pose/id.txt                        optional udf extra: 4x4 T12 (camera 1 -> camera 2)

* **kitti2012** (evaluation, :class:`Kitti2012Eval`; KITTI 2012 stereo/flow training)::

      ROOT/colored_0/id_10.png, id_11.png     left colour images at t and t+1
      ROOT/colored_1/id_10.png, id_11.png     right colour images
      ROOT/disp_occ/id_10.png, disp_noc/      disparity ground truth of frame 10 (16-bit)
      ROOT/flow_occ/id_10.png, flow_noc/      flow ground truth 10 -> 11 (16-bit)
      ROOT/calib/id.txt                       P0..P3 (K and baseline from P2, P3)

  KITTI 2012 has no object map, so no moving/static split. Other folders of the download
  (``image_0/``, ``image_1/``, ``disp_refl_*``) are ignored.

* **odometry** (:class:`OdometrySequence`; training on 00-08: :class:`OdometryPairs`)::

      ROOT/sequences/SS/image_2/000000.png, image_3/000000.png, calib.txt, times.txt
      ROOT/poses/SS.txt                       optional ground truth, camera-to-world

* **frames** (training on the user's own frames, :class:`FramePairs`, ``split="frames"``; any
  names in name order, PNG or JPEG, 8-bit colour, one size; the camera is given apart, a
  calibration file or ``fx`` and a baseline, :mod:`udf_lib.data.camera`)::

      ROOT/left/NAME.png, ROOT/right/NAME.png       the same names in both
      ROOT/image_02/[data/]NAME.png, ROOT/image_03/[data/]NAME.png

  A stereo video (a left and a right one, or one side by side) is decoded into such a folder
  first (:func:`udf_lib.data.videos.extract_stereo_video`).

Images come out as float32 ``(3, H, W)`` RGB tensors in ``[0, 1]`` at the network size
``size = (W, H)`` (``cv2.INTER_AREA`` when shrinking, ``cv2.INTER_LINEAR`` when enlarging);
``K`` is scaled to that size as :func:`udf_lib.geometry.scale_intrinsics` does
(``fx, cx`` times ``W / W0``; ``fy, cy`` times ``H / H0``).

Construction checks the layout by listing folders (no image is read; :class:`FramePairs` reads
its first frame for the images' size): a missing folder, calibration file or partner frame
raises :class:`DatasetError` naming it. Datasets hold only
paths and small arrays, so they work with ``DataLoader(num_workers > 0)``.
"""
from __future__ import annotations

from udf_lib.data.datasets.common import (PAPER_SIZE, DatasetError, load_image,
                                          mirror_intrinsics, resize_image)
from udf_lib.data.datasets.evaluation import (KITTI_EVAL_LAYOUTS, Kitti2012Eval, Kitti2015Eval,
                                              OdometrySequence, collate_eval)
from udf_lib.data.datasets.training import (OdometryPairs, RawPairs, stereo_mirror_swap,
                                            time_order_swap, training_pairs)
from udf_lib.data.datasets.frames import FramePairs, frame_folders, is_kitti_training_layout

__all__ = [
    "PAPER_SIZE",
    "DatasetError",
    "resize_image",
    "load_image",
    "mirror_intrinsics",
    "stereo_mirror_swap",
    "time_order_swap",
    "RawPairs",
    "OdometryPairs",
    "FramePairs",
    "frame_folders",
    "is_kitti_training_layout",
    "training_pairs",
    "Kitti2015Eval",
    "Kitti2012Eval",
    "KITTI_EVAL_LAYOUTS",
    "collate_eval",
    "OdometrySequence",
]
