from . import capture as capture
from .capture import (
    Capture as Capture,
    CaptureOptions as CaptureOptions,
    CaptureStatus as CaptureStatus,
    run_capture as run_capture,
)
from . import capture_rules as capture_rules
from .capture_rules import (
    advice as advice,
    board_motion as board_motion,
    Coverage as Coverage,
    coverage_of as coverage_of,
    FrameOutcome as FrameOutcome,
    GRID_CELLS as GRID_CELLS,
    KeepRule as KeepRule,
    Target as Target,
    view_features as view_features,
    ViewFeatures as ViewFeatures,
)
from . import health as health
from .health import (
    check_pair as check_pair,
    HealthCheck as HealthCheck,
    HealthMonitor as HealthMonitor,
    HealthOptions as HealthOptions,
    HealthState as HealthState,
    HealthStatus as HealthStatus,
)
from . import mono as mono
from .mono import (
    calibrate_camera as calibrate_camera,
    pinhole_flags as pinhole_flags,
)
from . import mono_verdict as mono_verdict
from .mono_verdict import (
    corner_coverage as corner_coverage,
    judge_camera as judge_camera,
    smooth_residuals as smooth_residuals,
)
from . import session as session
from .session import (
    FORMAT as FORMAT,
    FORMAT_VERSION as FORMAT_VERSION,
    KeptView as KeptView,
    MANIFEST as MANIFEST,
    now_text as now_text,
    Session as Session,
    session_folder as session_folder,
)
from . import stereo as stereo
from .stereo import (
    calibrate_stereo as calibrate_stereo,
    triangulated_depth as triangulated_depth,
)
from . import stereo_bundle as stereo_bundle
from .stereo_bundle import (
    bundle_adjust_rig as bundle_adjust_rig,
    camera_from_vector as camera_from_vector,
    compose_jacobian as compose_jacobian,
    intrinsics_vector as intrinsics_vector,
    n_intrinsics as n_intrinsics,
    pose_vector as pose_vector,
    project_with_jacobian as project_with_jacobian,
    StereoSolve as StereoSolve,
    vector_pose as vector_pose,
)
from . import stereo_pairs as stereo_pairs
from .stereo_pairs import (
    collect_pairs as collect_pairs,
    few_pairs_message as few_pairs_message,
    pairs_image_size as pairs_image_size,
    StereoPairs as StereoPairs,
    subset_pairs as subset_pairs,
)
from . import stereo_poses as stereo_poses
from .stereo_poses import (
    CHI2_6_MEDIAN as CHI2_6_MEDIAN,
    free_intrinsics_mask as free_intrinsics_mask,
    median_pose as median_pose,
    pose_covariance as pose_covariance,
    pose_deviation as pose_deviation,
    pose_from_points as pose_from_points,
    pose_mahalanobis as pose_mahalanobis,
    pose_residuals as pose_residuals,
    relative_pose_covariance as relative_pose_covariance,
    relative_poses as relative_poses,
    solve_stereo as solve_stereo,
    stereo_pinhole_flags as stereo_pinhole_flags,
)
from . import stereo_types as stereo_types
from .stereo_types import (
    DepthUncertainty as DepthUncertainty,
    ErrorStats as ErrorStats,
    IntrinsicsMode as IntrinsicsMode,
    PairResult as PairResult,
    positive_number as positive_number,
    StereoCalibration as StereoCalibration,
    StereoOptions as StereoOptions,
    StereoThresholds as StereoThresholds,
)
from . import stereo_verdict as stereo_verdict
from .stereo_verdict import (
    check_rectification as check_rectification,
    check_stereo as check_stereo,
    depth_table as depth_table,
    evaluate_rig as evaluate_rig,
)
from . import types as types
from .types import (
    CalibrationOptions as CalibrationOptions,
    MonoCalibration as MonoCalibration,
    VerdictThresholds as VerdictThresholds,
    ViewResult as ViewResult,
)
