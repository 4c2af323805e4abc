from . import epipolar as epipolar
from .epipolar import (
    epipolar_distances as epipolar_distances,
    epipolar_distances_normalized as epipolar_distances_normalized,
)
from . import features as features
from .features import (
    consistent_rectified_matches as consistent_rectified_matches,
    grey_image as grey_image,
    match_features as match_features,
    mutual_ratio_matches as mutual_ratio_matches,
    rectified_feature_offsets as rectified_feature_offsets,
)
from . import hartley as hartley
from .hartley import (
    estimate_fundamental as estimate_fundamental,
    fit_rectified_window as fit_rectified_window,
    pinhole_pixels as pinhole_pixels,
    rectify_uncalibrated as rectify_uncalibrated,
)
from . import rectification as rectification
from .rectification import (
    check_alpha as check_alpha,
    check_image_size as check_image_size,
    MIN_MATCHES as MIN_MATCHES,
    Rectification as Rectification,
    rectification_cameras as rectification_cameras,
    rectified_offsets as rectified_offsets,
    rectified_pair as rectified_pair,
    rectify_calibrated as rectify_calibrated,
    rectify_points as rectify_points,
    RectifyMethod as RectifyMethod,
)
from . import rectifier as rectifier
from .rectifier import (
    draw_rectified_pair as draw_rectified_pair,
    MAPS_FORMAT as MAPS_FORMAT,
    Rectifier as Rectifier,
)
from . import rig as rig
from .rig import (
    skew as skew,
    StereoRig as StereoRig,
)
from . import triangulation as triangulation
from .triangulation import (
    normalize_with_jacobian as normalize_with_jacobian,
    triangulate_normalized as triangulate_normalized,
    triangulate_points as triangulate_points,
)
from . import undistort as undistort
from .undistort import (
    Undistorter as Undistorter,
)
