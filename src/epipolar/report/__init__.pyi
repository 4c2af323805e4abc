from . import camera as camera
from .camera import (
    camera_body as camera_body,
    camera_report as camera_report,
    find_image as find_image,
    image_folders as image_folders,
    read_report_image as read_report_image,
)
from . import depth as depth
from .depth import (
    depth_report as depth_report,
)
from . import html as html
from .html import (
    esc as esc,
    fmt as fmt,
    img as img,
    MAX_CLOUD_POINTS as MAX_CLOUD_POINTS,
    page as page,
    PAIR_PX as PAIR_PX,
    para as para,
    PathLike as PathLike,
    section as section,
    table as table,
    THUMB_PX as THUMB_PX,
    verdict_html as verdict_html,
    viewer_html as viewer_html,
    write_report as write_report,
)
from . import plots as plots
from .plots import (
    board_outlines_cam as board_outlines_cam,
    distortion_shift_px as distortion_shift_px,
    plot_board_poses as plot_board_poses,
    plot_coverage as plot_coverage,
    plot_depth_uncertainty as plot_depth_uncertainty,
    plot_distortion_field as plot_distortion_field,
    plot_error_histogram as plot_error_histogram,
    plot_point_cloud as plot_point_cloud,
    plot_residual_radius as plot_residual_radius,
    plot_residual_vectors as plot_residual_vectors,
    plot_rig as plot_rig,
    plot_sectors as plot_sectors,
    plot_view_rms as plot_view_rms,
    png_bytes as png_bytes,
    thumbnail as thumbnail,
)
from . import rig as rig
from .rig import (
    matched_corners as matched_corners,
    rig_report as rig_report,
)
