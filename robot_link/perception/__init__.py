"""Perception in numpy: ZED detections and Mid-360 scans -> pedestrians and walls in odom.

Stages (each usable alone): ``cameras`` (frames, FOV, duplicate merging), ``tracking``
(constant-velocity Kalman tracker in the world frame), ``lidar`` (RANSAC walls, blind-spot
person clusters) and ``pipeline.Perception`` which ties them together. Arrays in, arrays
out; only the tracker and the pipeline keep state.
"""

from .cameras import (
                      DEFAULT_CAMERAS,
                      CameraDetections,
                      CameraExtrinsics,
                      CameraParams,
                      Merged,
                      camera_to_robot,
                      covered,
                      detections_in_robot,
                      in_fov,
                      merge_duplicates,
                      person_mask,
                      robot_to_camera,
                      robot_to_world,
)
from .lidar import Clusters, LidarParams, WallFit, detect_clusters, estimate_ceiling, fit_walls, point_segment_distance
from .pipeline import Perception, PerceptionParams
from .tracking import Tracker, TrackerParams

__all__ = [
    "DEFAULT_CAMERAS", "CameraDetections", "CameraExtrinsics", "CameraParams", "Clusters",
    "LidarParams", "Merged", "Perception", "PerceptionParams", "Tracker", "TrackerParams",
    "WallFit", "camera_to_robot", "covered", "detect_clusters", "detections_in_robot",
    "estimate_ceiling", "fit_walls", "in_fov", "merge_duplicates", "person_mask",
    "point_segment_distance", "robot_to_camera", "robot_to_world",
]
