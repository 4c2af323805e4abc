from . import camera as camera
from . import checks as checks
from . import clock as clock
from . import documents as documents
from . import errors as errors
from . import files as files
from . import geometry as geometry
from . import quality as quality
from . import units as units
from . import version as version
from .camera import CameraModel as CameraModel
from .camera import ImageCircle as ImageCircle
from .camera import ImageSize as ImageSize
from .camera import LensModel as LensModel
from .camera import ProjectionCovariance as ProjectionCovariance
from .checks import check_2d as check_2d
from .checks import check_int as check_int
from .checks import check_real as check_real
from .checks import describe_value as describe_value
from .checks import is_int as is_int
from .checks import is_real as is_real
from .clock import (
    utc_ms as utc_ms,
)
from .documents import MAX_DEPTH as MAX_DEPTH
from .documents import json_number as json_number
from .documents import parse_json as parse_json
from .documents import parse_yaml as parse_yaml
from .errors import CalibrationError as CalibrationError
from .errors import EpipolarError as EpipolarError
from .errors import FileFormatError as FileFormatError
from .errors import InputError as InputError
from .files import MAX_TEXT_BYTES as MAX_TEXT_BYTES
from .files import PathLike as PathLike
from .files import atomic_write_bytes as atomic_write_bytes
from .files import atomic_write_text as atomic_write_text
from .files import atomic_writer as atomic_writer
from .files import check_input_file as check_input_file
from .files import check_outputs as check_outputs
from .files import encode_image as encode_image
from .files import read_text_file as read_text_file
from .files import write_image as write_image
from .geometry import Pose as Pose
from .geometry import as_points as as_points
from .geometry import look_at as look_at
from .geometry import rotation_about as rotation_about
from .geometry import tilt_angle as tilt_angle
from .quality import Reason as Reason
from .quality import Severity as Severity
from .quality import Verdict as Verdict
from .quality import verdict_of as verdict_of
from .units import format_length as format_length
from .units import parse_length as parse_length
from .units import parse_range as parse_range
from .version import (
    __version__ as __version__,
)
