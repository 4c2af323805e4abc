from . import camera_file as camera_file
from .camera_file import (
    CALIBRATION_FIELDS as CALIBRATION_FIELDS,
    calibration_from_dict as calibration_from_dict,
    CAMERA_FORMAT as CAMERA_FORMAT,
    camera_from_dict as camera_from_dict,
    camera_to_dict as camera_to_dict,
    field_pose as field_pose,
    has_calibration_record as has_calibration_record,
    load_calibration as load_calibration,
    load_camera as load_camera,
    load_camera_file as load_camera_file,
    reason_from_dict as reason_from_dict,
    save_camera as save_camera,
    split_calibration as split_calibration,
)
from . import depth_files as depth_files
from .depth_files import (
    check_2d as check_2d,
    check_input_file as check_input_file,
    DEPTH_PNG_MAX_M as DEPTH_PNG_MAX_M,
    info_txt_ndisp as info_txt_ndisp,
    info_txt_scale as info_txt_scale,
    PathLike as PathLike,
    read_depth_png as read_depth_png,
    read_disparity as read_disparity,
    read_input_bytes as read_input_bytes,
    read_pfm as read_pfm,
    read_ply as read_ply,
    read_single_channel_image as read_single_channel_image,
    write_depth_png as write_depth_png,
    write_pfm as write_pfm,
    write_ply as write_ply,
)
from . import distances as distances
from .distances import (
    DISTANCES_FORMAT as DISTANCES_FORMAT,
    DistancesReport as DistancesReport,
    one_line as one_line,
    read_distances as read_distances,
    Status as Status,
    time_text as time_text,
    write_distances as write_distances,
)
from . import fields as fields
from .fields import (
    bad_field as bad_field,
    check_format as check_format,
    check_intrinsics as check_intrinsics,
    describe_format as describe_format,
    dumps as dumps,
    field_array as field_array,
    field_bool as field_bool,
    field_integer as field_integer,
    field_list as field_list,
    field_matrix_or_null as field_matrix_or_null,
    field_number as field_number,
    field_object as field_object,
    field_string as field_string,
    FORMAT_NOUNS as FORMAT_NOUNS,
    is_number as is_number,
    jsonable as jsonable,
    now_utc as now_utc,
    OTHER_FORMATS as OTHER_FORMATS,
    require_field as require_field,
    shape_text as shape_text,
)
from . import kalibr as kalibr
from .kalibr import (
    export_kalibr_camchain as export_kalibr_camchain,
)
from . import kitti as kitti
from .kitti import (
    import_kitti as import_kitti,
)
from . import middlebury as middlebury
from .middlebury import (
    GroundTruthScene as GroundTruthScene,
    import_middlebury as import_middlebury,
    load_middlebury_scene as load_middlebury_scene,
    middlebury_scenes as middlebury_scenes,
    read_mask as read_mask,
)
from . import opencv as opencv
from .opencv import (
    check_count as check_count,
    cv_image_size as cv_image_size,
    cv_matrix as cv_matrix,
    cv_number as cv_number,
    export_opencv_stereo as export_opencv_stereo,
    export_opencv_yaml as export_opencv_yaml,
    first_key as first_key,
    FISHEYE_NAMES as FISHEYE_NAMES,
    import_opencv_stereo as import_opencv_stereo,
    import_opencv_yaml as import_opencv_yaml,
    MODEL_BY_COUNT as MODEL_BY_COUNT,
    model_hint as model_hint,
    open_filestorage as open_filestorage,
    refuse_epipolar_file as refuse_epipolar_file,
    ROS_MODELS as ROS_MODELS,
)
from . import rig_file as rig_file
from .rig_file import (
    check_rectification_fields as check_rectification_fields,
    export_parts as export_parts,
    has_stereo_record as has_stereo_record,
    load_rig as load_rig,
    load_rig_file as load_rig_file,
    load_stereo_calibration as load_stereo_calibration,
    rectification_from_dict as rectification_from_dict,
    rectified_baseline_axis as rectified_baseline_axis,
    RIG_FORMAT as RIG_FORMAT,
    rig_from_dict as rig_from_dict,
    rig_rectification as rig_rectification,
    rig_to_dict as rig_to_dict,
    same_camera as same_camera,
    save_rig as save_rig,
    split_rig as split_rig,
    stereo_calibration_from_dict as stereo_calibration_from_dict,
)
from . import ros as ros
from .ros import (
    export_ros_stereo as export_ros_stereo,
    export_ros_yaml as export_ros_yaml,
    import_ros_yaml as import_ros_yaml,
    ros_text as ros_text,
)
from . import tracks as tracks
from .tracks import (
    parse_udp_address as parse_udp_address,
    read_track_csv as read_track_csv,
    TRACK_COLUMNS as TRACK_COLUMNS,
    TrackCsvWriter as TrackCsvWriter,
    UdpSender as UdpSender,
)
