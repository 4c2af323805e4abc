"""Deprecated import paths of epipolar 0.1 (one module per stage in one flat package).

epipolar 0.2 moved every module into a subpackage per pipeline stage (see
docs/architecture.md). The old paths keep working for one release: ``import
epipolar.camera`` or ``from epipolar.stereo import calibrate_stereo`` give the same
objects from their new homes with a :class:`DeprecationWarning` that names the new path.
They will be removed in 0.3.

The table is data (module names as strings), so nothing here imports another stage. This module
loads only when an old path is used (:mod:`epipolar._deprecated` is the door).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import types
import warnings
from typing import Any

__all__ = ["MOVED", "moved_attribute", "old_module_spec"]

#: old module -> {new module: names}
MOVED: dict[str, dict[str, tuple[str, ...]]] = {
    "epipolar.errors": {
        "epipolar.core.errors": (
            "CalibrationError", "EpipolarError", "FileFormatError", "InputError",
        ),
    },
    "epipolar.units": {
        "epipolar.core.units": (
            "format_length", "parse_length", "parse_range",
        ),
    },
    "epipolar.quality": {
        "epipolar.core.quality": (
            "Reason", "Severity", "Verdict", "verdict_of",
        ),
    },
    "epipolar.geometry": {
        "epipolar.core.geometry": (
            "Pose", "as_points", "look_at", "rotation_about", "tilt_angle",
        ),
    },
    "epipolar.camera": {
        "epipolar.core.camera": (
            "CameraModel", "ImageSize", "LensModel",
        ),
    },
    "epipolar.board": {
        "epipolar.targets.board": (
            "Board", "BoardKind", "load_board_file", "parse_board",
        ),
    },
    "epipolar.printing": {
        "epipolar.targets.printing": (
            "MAX_DPI", "MIN_DPI", "MIN_QUIET_ZONE_FRACTION", "M_PER_INCH", "PT_PER_M", "Paper",
            "SUPPORTED_SUFFIXES", "SheetLayout", "layout_sheet", "save_board_sheet",
        ),
    },
    "epipolar.capture_sources": {
        "epipolar.sources.frames": (
            "CameraSettings", "DeviceSource", "DeviceStoppedError", "apply_settings", "available_cameras",
            "source_fps",
        ),
        "epipolar.sources.stereo": (
            "SideBySideSource", "StereoSource",
        ),
    },
    "epipolar.pairs": {
        "epipolar.sources.pairs": (
            "Inputs", "PairLayout", "StereoPair", "file_number", "pair_files", "pair_side_by_side",
            "split_side_by_side",
        ),
        "epipolar.sources.stereo": (
            "FramePair",
        ),
        "epipolar.sources.videos": (
            "VideoPairs", "extract_pairs", "pair_videos",
        ),
    },
    "epipolar.markers": {
        "epipolar.detection.markers": (
            "MarkerDetection", "detect_markers", "marker_corners_m", "parse_dictionary",
        ),
        "epipolar.tracking.markers": (
            "MarkerPose", "estimate_marker_pose", "triangulate_marker",
        ),
    },
    "epipolar.rectification": {
        "epipolar.stereo.features": (
            "consistent_rectified_matches", "grey_image", "match_features", "rectified_feature_offsets",
        ),
        "epipolar.stereo.hartley": (
            "estimate_fundamental", "pinhole_pixels", "rectify_uncalibrated",
        ),
        "epipolar.stereo.rectification": (
            "MIN_MATCHES", "Rectification", "RectifyMethod", "check_alpha", "check_image_size",
            "rectification_cameras", "rectified_offsets", "rectify_calibrated", "rectify_points",
        ),
        "epipolar.stereo.rectifier": (
            "MAPS_FORMAT", "Rectifier", "draw_rectified_pair",
        ),
    },
    "epipolar.undistort": {
        "epipolar.stereo.undistort": (
            "Undistorter",
        ),
    },
    "epipolar.health": {
        "epipolar.calibration.health": (
            "HealthCheck", "HealthMonitor", "HealthOptions", "HealthState", "HealthStatus", "check_pair",
        ),
    },
    "epipolar.capture": {
        "epipolar.calibration.capture": (
            "Capture", "CaptureOptions", "CaptureStatus", "run_capture",
        ),
        "epipolar.calibration.capture_rules": (
            "Coverage", "FrameOutcome", "GRID_CELLS", "KeepRule", "Target", "ViewFeatures", "advice",
            "board_motion", "coverage_of", "view_features",
        ),
        "epipolar.calibration.session": (
            "FORMAT", "FORMAT_VERSION", "KeptView", "MANIFEST", "Session", "now_text", "session_folder",
        ),
        "epipolar.detection.drawing": (
            "draw_detection",
        ),
        "epipolar.sources.live": (
            "FrameReader", "single_reader", "stereo_reader",
        ),
        "epipolar.synth.sweeps": (
            "StereoSweepTruth", "SweepTruth", "render_stereo_sweep_videos", "render_sweep_video",
        ),
    },
    "epipolar.disparity": {
        "epipolar.depth.disparity": (
            "DisparityMap", "DisparityMatcher", "DisparityOptions", "LRCheck", "Matcher", "Preset", "SgbmMode",
            "compute_disparity", "disparity_for_depth", "disparity_range",
        ),
        "epipolar.depth.refine": (
            "REFINE_SIGMA", "fill_holes", "grey_float", "refine_disparity",
        ),
    },
    "epipolar.runmode": {
        "epipolar.apps.run_options": (
            "parse_period", "parse_rows",
        ),
        "epipolar.apps.runmode": (
            "CycleResult", "EXIT_INTERRUPTED", "EXIT_SOURCE_FAILED", "HealthMonitorLike", "RunMode",
            "RunOptions", "RunSummary", "time_cycles",
        ),
        "epipolar.apps.show": (
            "ShowKind", "render_show",
        ),
        "epipolar.apps.triggers": (
            "continuous_trigger", "lines_trigger", "period_trigger",
        ),
        "epipolar.depth.sectors": (
            "MIN_VALID_PIXELS", "SectorDistance", "check_n_sectors", "empty_sectors", "focal_centre",
            "row_band", "sector_distances", "sector_edges_deg",
        ),
        "epipolar.io.distances": (
            "DISTANCES_FORMAT", "DistancesReport", "Status", "one_line", "read_distances", "time_text",
            "write_distances",
        ),
        "epipolar.sources.stereo": (
            "ReadAhead", "open_pairs",
        ),
    },
    "epipolar.depthio": {
        "epipolar.depth.colour": (
            "colorize", "nice_ticks",
        ),
        "epipolar.io.depth_files": (
            "DEPTH_PNG_MAX_M", "PathLike", "check_input_file", "info_txt_ndisp", "info_txt_scale",
            "read_depth_png", "read_disparity", "read_input_bytes", "read_pfm", "read_ply",
            "read_single_channel_image", "write_depth_png", "write_pfm", "write_ply",
        ),
    },
    "epipolar.evaluation": {
        "epipolar.depth.evaluation": (
            "DisparityScores", "PathLike", "evaluate_disparity",
        ),
        "epipolar.io.middlebury": (
            "GroundTruthScene", "load_middlebury_scene", "middlebury_scenes", "read_mask",
        ),
    },
    "epipolar.scene": {
        "epipolar.synth.depth_sets": (
            "SyntheticDepthPair", "load_depth_scene", "render_stereo_scene",
        ),
        "epipolar.synth.scenes": (
            "CENTRE_CACHE_SIZE", "CHUNK_RAYS", "DEFAULT_OPTIONS", "DepthScene", "MAX_PANELS", "Panel",
            "SCENE_FORMAT", "check_seed", "check_unit_vector", "check_vector", "depth_scene", "feature_for",
            "frozen_array", "left_camera_of", "plane_scene", "texture", "waves",
        ),
        "epipolar.synth.trace": (
            "check_pose", "rectified_depth", "rectified_disparity", "rectified_panel_index", "render_scene",
            "scene_depth", "scene_panel_index",
        ),
    },
    "epipolar.plots": {
        "epipolar.report.plots": (
            "board_outlines_cam", "distortion_shift_px", "plot_board_poses", "plot_coverage",
            "plot_depth_uncertainty", "plot_distortion_field", "plot_error_histogram", "plot_point_cloud",
            "plot_residual_radius", "plot_residual_vectors", "plot_rig", "plot_sectors", "plot_view_rms",
            "png_bytes", "thumbnail",
        ),
    },
    "epipolar.capture_web": {
        "epipolar.apps.capture_web": (
            "CaptureServer", "PAGE", "check_port",
        ),
    },
    "epipolar.stereo": {
        "epipolar.calibration.stereo": (
            "calibrate_stereo", "triangulated_depth",
        ),
        "epipolar.calibration.stereo_bundle": (
            "StereoSolve", "bundle_adjust_rig", "camera_from_vector", "compose_jacobian", "intrinsics_vector",
            "n_intrinsics", "pose_vector", "project_with_jacobian", "vector_pose",
        ),
        "epipolar.calibration.stereo_pairs": (
            "StereoPairs", "collect_pairs", "few_pairs_message", "pairs_image_size", "subset_pairs",
        ),
        "epipolar.calibration.stereo_poses": (
            "CHI2_6_MEDIAN", "free_intrinsics_mask", "median_pose", "pose_covariance", "pose_deviation",
            "pose_from_points", "pose_mahalanobis", "pose_residuals", "relative_pose_covariance",
            "relative_poses", "solve_stereo", "stereo_pinhole_flags",
        ),
        "epipolar.calibration.stereo_types": (
            "DepthUncertainty", "ErrorStats", "IntrinsicsMode", "PairResult", "StereoCalibration",
            "StereoOptions", "StereoThresholds", "positive_number",
        ),
        "epipolar.calibration.stereo_verdict": (
            "check_rectification", "check_stereo", "depth_table", "evaluate_rig",
        ),
    },
    "epipolar.tracking": {
        "epipolar.io.tracks": (
            "TRACK_COLUMNS", "TrackCsvWriter", "UdpSender", "parse_udp_address", "read_track_csv",
        ),
        "epipolar.stereo.triangulation": (
            "normalize_with_jacobian", "triangulate_normalized", "triangulate_points",
        ),
    },
    "epipolar.io": {
        "epipolar.core.files": (
            "PathLike", "atomic_write_bytes", "atomic_write_text", "read_text_file",
        ),
    },
}

_PACKAGES = frozenset((
    "epipolar.stereo",
    "epipolar.tracking",
    "epipolar.io",
    "epipolar.sources",
    "epipolar.detection",
    "epipolar.calibration",
    "epipolar.depth",
    "epipolar.synth",
    "epipolar.report",
))


def _where(old: str, name: str) -> str | None:
    for new, names in MOVED.get(old, {}).items():
        if name in names:
            return new
    return None


def moved_attribute(old: str, name: str) -> Any:
    """The object ``old.name`` of 0.1 from its new module, with a DeprecationWarning.

    Raises
    ------
    AttributeError
        If ``old`` had no such public name.
    """
    new = _where(old, name)
    if new is None:
        raise AttributeError(f"module {old!r} has no attribute {name!r}")
    warnings.warn(f"{old}.{name} moved to {new}.{name}; the old path is deprecated and goes in epipolar 0.3",
                  DeprecationWarning, stacklevel=3)
    return getattr(importlib.import_module(new), name)


class _OldModule(importlib.abc.Loader):
    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType | None:
        return None

    def exec_module(self, module: types.ModuleType) -> None:
        old = module.__name__
        module.__doc__ = f"Deprecated: {old} of epipolar 0.1; see epipolar._compat."

        def __getattr__(name: str) -> Any:
            return moved_attribute(old, name)

        module.__getattr__ = __getattr__  # type: ignore[method-assign]
        module.__all__ = sorted(n for names in MOVED[old].values() for n in names)  # type: ignore[attr-defined]


def old_module_spec(fullname: str) -> importlib.machinery.ModuleSpec | None:
    """The spec of ``fullname`` when it is a 0.1 module path (not a package of today), else None.

    Asked by :mod:`epipolar._deprecated`'s finder, which the import system reaches only for names
    no real module has."""
    if fullname in MOVED and fullname not in _PACKAGES:
        return importlib.machinery.ModuleSpec(fullname, _OldModule())
    return None
