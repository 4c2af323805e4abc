from . import ball as ball
from .ball import (
    ball_trajectory as ball_trajectory,
    BALL_TRUTH_FORMAT as BALL_TRUTH_FORMAT,
    BallSequence as BallSequence,
    render_ball as render_ball,
    render_ball_sequence as render_ball_sequence,
)
from . import boards as boards
from .boards import (
    background_image as background_image,
    board_corners_px as board_corners_px,
    CHUNK_SAMPLES as CHUNK_SAMPLES,
    default_distances as default_distances,
    lighting as lighting,
    outline_board as outline_board,
    plane_hits as plane_hits,
    random_board_poses as random_board_poses,
    render_board as render_board,
    rotation_to as rotation_to,
    SHEET_MARGIN_QUIET_ZONES as SHEET_MARGIN_QUIET_ZONES,
    sheet_rect as sheet_rect,
    supersample as supersample,
    visible_points as visible_points,
)
from . import calibration_sets as calibration_sets
from .calibration_sets import (
    load_truth as load_truth,
    output_folder as output_folder,
    read_truth_json as read_truth_json,
    render_calibration_set as render_calibration_set,
    set_poses as set_poses,
    SyntheticSet as SyntheticSet,
    SyntheticView as SyntheticView,
    to_json as to_json,
    truth_board_from_dict as truth_board_from_dict,
    truth_camera_from_dict as truth_camera_from_dict,
    truth_camera_to_dict as truth_camera_to_dict,
)
from . import cameras as cameras
from .cameras import (
    demo_camera as demo_camera,
    demo_rig as demo_rig,
)
from . import depth_sets as depth_sets
from .depth_sets import (
    load_depth_scene as load_depth_scene,
    png_bytes as png_bytes,
    render_stereo_scene as render_stereo_scene,
    SyntheticDepthPair as SyntheticDepthPair,
)
from . import markers as markers
from .markers import (
    render_marker as render_marker,
    render_reflectance as render_reflectance,
)
from . import options as options
from .options import (
    Background as Background,
    check_number as check_number,
    check_type as check_type,
    RenderOptions as RenderOptions,
    STEREO_TRUTH_FORMAT as STEREO_TRUTH_FORMAT,
    TRUTH_FORMAT as TRUTH_FORMAT,
)
from . import rays as rays
from .rays import (
    camera_key as camera_key,
    RAY_CACHE_SIZE as RAY_CACHE_SIZE,
    ray_map as ray_map,
    ROUND_TRIP_TOL_PX as ROUND_TRIP_TOL_PX,
    sample_weights as sample_weights,
    unproject_checked as unproject_checked,
)
from . import scenes as scenes
from .scenes import (
    CENTRE_CACHE_SIZE as CENTRE_CACHE_SIZE,
    check_seed as check_seed,
    check_unit_vector as check_unit_vector,
    check_vector as check_vector,
    CHUNK_RAYS as CHUNK_RAYS,
    DEFAULT_OPTIONS as DEFAULT_OPTIONS,
    depth_scene as depth_scene,
    DepthScene as DepthScene,
    feature_for as feature_for,
    frozen_array as frozen_array,
    left_camera_of as left_camera_of,
    MAX_PANELS as MAX_PANELS,
    Panel as Panel,
    plane_scene as plane_scene,
    SCENE_FORMAT as SCENE_FORMAT,
    texture as texture,
    waves as waves,
)
from . import stereo_sets as stereo_sets
from .stereo_sets import (
    load_stereo_truth as load_stereo_truth,
    random_stereo_board_poses as random_stereo_board_poses,
    render_stereo_set as render_stereo_set,
    SyntheticStereoPair as SyntheticStereoPair,
    SyntheticStereoSet as SyntheticStereoSet,
)
from . import sweeps as sweeps
from .sweeps import (
    render_stereo_sweep_videos as render_stereo_sweep_videos,
    render_sweep_video as render_sweep_video,
    StereoSweepTruth as StereoSweepTruth,
    SweepTruth as SweepTruth,
)
from . import trace as trace
from .trace import (
    check_pose as check_pose,
    rectified_depth as rectified_depth,
    rectified_disparity as rectified_disparity,
    rectified_panel_index as rectified_panel_index,
    render_scene as render_scene,
    scene_depth as scene_depth,
    scene_panel_index as scene_panel_index,
)
