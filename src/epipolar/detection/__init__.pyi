from . import charuco as charuco
from .charuco import (
    charuco_spacing as charuco_spacing,
    check_charuco_corners as check_charuco_corners,
    detect_charuco as detect_charuco,
)
from . import chessboard as chessboard
from .chessboard import (
    detect_chessboard as detect_chessboard,
)
from . import circles as circles
from .circles import (
    detect_circles as detect_circles,
)
from . import common as common
from .common import (
    blur_figure as blur_figure,
    chessboard_numbering as chessboard_numbering,
    corner_profile as corner_profile,
    corner_sharpness as corner_sharpness,
    grid_outliers as grid_outliers,
    grid_spacing as grid_spacing,
    half_windows as half_windows,
    near_edge as near_edge,
    noise_dominated as noise_dominated,
    orientation_sign as orientation_sign,
    predict_from_neighbours as predict_from_neighbours,
    reduced_again as reduced_again,
    reduced_copy_of as reduced_copy_of,
    ReducedCopy as ReducedCopy,
    subpix as subpix,
    SUBPIX_CRITERIA as SUBPIX_CRITERIA,
    x_junction as x_junction,
)
from . import detect as detect
from .detect import (
    check_set as check_set,
    detect_board as detect_board,
    detect_file as detect_file,
    detect_images as detect_images,
    DetectionCache as DetectionCache,
)
from . import drawing as drawing
from .drawing import (
    draw_detection as draw_detection,
)
from . import markers as markers
from .markers import (
    detect_markers as detect_markers,
    marker_corners_m as marker_corners_m,
    MarkerDetection as MarkerDetection,
    parse_dictionary as parse_dictionary,
)
from . import types as types
from .types import (
    Detection as Detection,
    DetectionStatus as DetectionStatus,
    DetectOptions as DetectOptions,
    DETECTOR_VERSION as DETECTOR_VERSION,
)
