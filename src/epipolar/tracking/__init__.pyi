from . import blobs as blobs
from .blobs import (
    Blob as Blob,
    centroid_sigma_px as centroid_sigma_px,
    detect_blobs as detect_blobs,
)
from . import color as color
from .color import (
    check_color_image as check_color_image,
    ColorRange as ColorRange,
    COLORS as COLORS,
    H_MAX as H_MAX,
    parse_color as parse_color,
    pick_color as pick_color,
)
from . import filter as filter
from .filter import (
    ConstantVelocityFilter as ConstantVelocityFilter,
)
from . import markers as markers
from .markers import (
    estimate_marker_pose as estimate_marker_pose,
    MarkerPose as MarkerPose,
    triangulate_marker as triangulate_marker,
)
from . import tracker as tracker
from .tracker import (
    DenseStats as DenseStats,
    draw_track as draw_track,
    TRACK_FORMAT as TRACK_FORMAT,
    track_pairs as track_pairs,
    Tracker as Tracker,
    TrackOptions as TrackOptions,
    TrackPoint as TrackPoint,
    TrackState as TrackState,
)
