from . import blobs as blobs
from . import color as color
from . import filter as filter
from . import markers as markers
from . import tracker as tracker
from .blobs import Blob as Blob
from .blobs import centroid_sigma_px as centroid_sigma_px
from .blobs import detect_blobs as detect_blobs
from .color import COLORS as COLORS
from .color import H_MAX as H_MAX
from .color import ColorRange as ColorRange
from .color import check_color_image as check_color_image
from .color import parse_color as parse_color
from .color import pick_color as pick_color
from .filter import (
    ConstantVelocityFilter as ConstantVelocityFilter,
)
from .markers import MarkerPose as MarkerPose
from .markers import estimate_marker_pose as estimate_marker_pose
from .markers import triangulate_marker as triangulate_marker
from .tracker import TRACK_FORMAT as TRACK_FORMAT
from .tracker import DenseStats as DenseStats
from .tracker import Tracker as Tracker
from .tracker import TrackOptions as TrackOptions
from .tracker import TrackPoint as TrackPoint
from .tracker import TrackState as TrackState
from .tracker import draw_track as draw_track
from .tracker import track_pairs as track_pairs
