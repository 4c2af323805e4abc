from . import array as array
from . import array_plots as array_plots
from . import camera as camera
from . import depth as depth
from . import html as html
from . import plots as plots
from . import rig as rig
from . import timeline as timeline
from . import uncertainty_plots as uncertainty_plots
from .array import (
    array_report as array_report,
)
from .array_plots import array_lines as array_lines
from .array_plots import plot_array as plot_array
from .array_plots import plot_array_coverage as plot_array_coverage
from .array_plots import plot_pair_errors as plot_pair_errors
from .camera import camera_body as camera_body
from .camera import camera_report as camera_report
from .camera import find_image as find_image
from .camera import image_folders as image_folders
from .camera import read_report_image as read_report_image
from .camera import uncertainty_text as uncertainty_text
from .depth import (
    depth_report as depth_report,
)
from .html import MAX_CLOUD_POINTS as MAX_CLOUD_POINTS
from .html import PAIR_PX as PAIR_PX
from .html import THUMB_PX as THUMB_PX
from .html import PathLike as PathLike
from .html import esc as esc
from .html import fmt as fmt
from .html import img as img
from .html import page as page
from .html import para as para
from .html import section as section
from .html import table as table
from .html import verdict_html as verdict_html
from .html import viewer_html as viewer_html
from .html import write_report as write_report
from .plots import board_outlines_cam as board_outlines_cam
from .plots import board_poses_figure as board_poses_figure
from .plots import distortion_shift_px as distortion_shift_px
from .plots import figure_png as figure_png
from .plots import plan_axes as plan_axes
from .plots import plot_board_poses as plot_board_poses
from .plots import plot_coverage as plot_coverage
from .plots import plot_depth_uncertainty as plot_depth_uncertainty
from .plots import plot_distortion_field as plot_distortion_field
from .plots import plot_error_histogram as plot_error_histogram
from .plots import plot_point_cloud as plot_point_cloud
from .plots import plot_residual_radius as plot_residual_radius
from .plots import plot_residual_vectors as plot_residual_vectors
from .plots import plot_rig as plot_rig
from .plots import plot_sectors as plot_sectors
from .plots import plot_view_rms as plot_view_rms
from .plots import png_bytes as png_bytes
from .plots import thumbnail as thumbnail
from .rig import matched_corners as matched_corners
from .rig import rig_report as rig_report
from .timeline import plot_timeline as plot_timeline
from .timeline import timeline_report as timeline_report
from .timeline import write_timeline as write_timeline
from .uncertainty_plots import contour_levels as contour_levels
from .uncertainty_plots import plot_diff_map as plot_diff_map
from .uncertainty_plots import plot_uncertainty_map as plot_uncertainty_map
from .uncertainty_plots import uncertainty_grid as uncertainty_grid
from .uncertainty_plots import uncertainty_title as uncertainty_title
