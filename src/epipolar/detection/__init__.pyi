from . import charuco as charuco
from . import chessboard as chessboard
from . import circles as circles
from . import common as common
from . import detect as detect
from . import drawing as drawing
from . import markers as markers
from . import points3d as points3d
from . import types as types
from .charuco import charuco_spacing as charuco_spacing
from .charuco import check_charuco_corners as check_charuco_corners
from .charuco import detect_charuco as detect_charuco
from .chessboard import (
    detect_chessboard as detect_chessboard,
)
from .circles import (
    detect_circles as detect_circles,
)
from .common import SUBPIX_CRITERIA as SUBPIX_CRITERIA
from .common import ReducedCopy as ReducedCopy
from .common import blur_figure as blur_figure
from .common import chessboard_numbering as chessboard_numbering
from .common import corner_profile as corner_profile
from .common import corner_sharpness as corner_sharpness
from .common import grid_outliers as grid_outliers
from .common import grid_spacing as grid_spacing
from .common import half_windows as half_windows
from .common import near_edge as near_edge
from .common import noise_dominated as noise_dominated
from .common import orientation_sign as orientation_sign
from .common import predict_from_neighbours as predict_from_neighbours
from .common import reduced_again as reduced_again
from .common import reduced_copy_of as reduced_copy_of
from .common import subpix as subpix
from .common import x_junction as x_junction
from .detect import DetectionCache as DetectionCache
from .detect import check_set as check_set
from .detect import detect_board as detect_board
from .detect import detect_file as detect_file
from .detect import detect_images as detect_images
from .drawing import (
    draw_detection as draw_detection,
)
from .markers import MarkerDetection as MarkerDetection
from .markers import detect_markers as detect_markers
from .markers import marker_corners_m as marker_corners_m
from .markers import parse_dictionary as parse_dictionary
from .points3d import detect_points3d as detect_points3d
from .points3d import detect_points3d_images as detect_points3d_images
from .types import DETECTOR_VERSION as DETECTOR_VERSION
from .types import Detection as Detection
from .types import DetectionStatus as DetectionStatus
from .types import DetectOptions as DetectOptions
