"""Perception: the overhead camera sees the desk's and the robot's tags, and the sheet by its
tags or its outline.

Layers: it uses the state, geometry and robot modules below it and nothing above (control
consumes its poses). OpenCV and pupil-apriltags are the optional ``[camera]`` extra: importing
this package never imports them; the first function that needs one does, and raises
:class:`mobipulator.errors.MissingDependencyError` when it is missing.

- :mod:`.layout`: the layout file (tags, optional intrinsics), docs/camera.md.
- :mod:`.camera`: pinhole + distortion model, camera placement.
- :mod:`.detect`: tag detection (OpenCV ArucoDetector, pupil-apriltags), one corner order.
- :mod:`.poses`: camera pose, focal estimate, ray-plane intersection, planar least squares.
- :mod:`.tracker`: an image to a :class:`TrackResult`.
- :mod:`.sheet_outline`: the sheet's rectangle fitted to its edges (no tags on it).
- :mod:`.render`: the synthetic camera; :mod:`.desk_view`: a frame rectified onto the
  desk.
- :mod:`.calibrate`: intrinsics from ChArUco photos; :mod:`.markers`: printable tags;
  :mod:`.overlay`: what the tracker found drawn on the frame; :mod:`.sources`: image, video or
  device frames; :mod:`.io`: image files; :mod:`._cv`: OpenCV imported on first use.

:func:`opencv` is the ``cv2`` module, imported on first use (a MissingDependencyError without
the extra); :func:`quiet_native_stderr` keeps what native code prints off stderr.
"""

from mobipulator.perception._cv import cv2 as opencv
from mobipulator.perception._cv import quiet_stderr as quiet_native_stderr
from mobipulator.perception.camera import Camera, CameraPose, look_at, overhead_camera
from mobipulator.perception.layout import (
    CameraIntrinsics,
    Layout,
    SceneSize,
    TagSpec,
    layout_from_dict,
    load_layout,
)
from mobipulator.perception.render import RenderOptions, SyntheticCamera, render
from mobipulator.perception.tracker import Tracker, TrackOptions, TrackResult, track

__all__ = [
    "Camera",
    "CameraIntrinsics",
    "CameraPose",
    "Layout",
    "RenderOptions",
    "SceneSize",
    "SyntheticCamera",
    "TagSpec",
    "TrackOptions",
    "TrackResult",
    "Tracker",
    "layout_from_dict",
    "load_layout",
    "look_at",
    "opencv",
    "overhead_camera",
    "quiet_native_stderr",
    "render",
    "track",
]
