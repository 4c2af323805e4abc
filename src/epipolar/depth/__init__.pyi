from . import colour as colour
from .colour import (
    colorize as colorize,
    nice_ticks as nice_ticks,
)
from . import disparity as disparity
from .disparity import (
    compute_disparity as compute_disparity,
    disparity_for_depth as disparity_for_depth,
    disparity_range as disparity_range,
    DisparityMap as DisparityMap,
    DisparityMatcher as DisparityMatcher,
    DisparityOptions as DisparityOptions,
    LRCheck as LRCheck,
    Matcher as Matcher,
    Preset as Preset,
    SgbmMode as SgbmMode,
)
from . import evaluation as evaluation
from .evaluation import (
    DisparityScores as DisparityScores,
    evaluate_disparity as evaluate_disparity,
    PathLike as PathLike,
)
from . import refine as refine
from .refine import (
    fill_holes as fill_holes,
    grey_float as grey_float,
    refine_disparity as refine_disparity,
    REFINE_SIGMA as REFINE_SIGMA,
)
from . import sectors as sectors
from .sectors import (
    check_n_sectors as check_n_sectors,
    empty_sectors as empty_sectors,
    focal_centre as focal_centre,
    MIN_VALID_PIXELS as MIN_VALID_PIXELS,
    row_band as row_band,
    sector_distances as sector_distances,
    sector_edges_deg as sector_edges_deg,
    SectorDistance as SectorDistance,
)
from . import stereo_depth as stereo_depth
from .stereo_depth import (
    DEFAULT_DISPARITY_SIGMA_PX as DEFAULT_DISPARITY_SIGMA_PX,
    depth_from_disparity as depth_from_disparity,
    depth_sigma as depth_sigma,
    DepthFrame as DepthFrame,
    point_cloud as point_cloud,
    points_from_disparity as points_from_disparity,
    StereoDepth as StereoDepth,
)
