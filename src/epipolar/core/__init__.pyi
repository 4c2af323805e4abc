from . import camera as camera
from .camera import (
    CameraModel as CameraModel,
    ImageSize as ImageSize,
    LensModel as LensModel,
)
from . import errors as errors
from .errors import (
    CalibrationError as CalibrationError,
    EpipolarError as EpipolarError,
    FileFormatError as FileFormatError,
    InputError as InputError,
)
from . import files as files
from .files import (
    atomic_write_bytes as atomic_write_bytes,
    atomic_write_text as atomic_write_text,
    PathLike as PathLike,
    read_text_file as read_text_file,
)
from . import geometry as geometry
from .geometry import (
    as_points as as_points,
    look_at as look_at,
    Pose as Pose,
    rotation_about as rotation_about,
    tilt_angle as tilt_angle,
)
from . import quality as quality
from .quality import (
    Reason as Reason,
    Severity as Severity,
    Verdict as Verdict,
    verdict_of as verdict_of,
)
from . import units as units
from .units import (
    format_length as format_length,
    parse_length as parse_length,
    parse_range as parse_range,
)
from . import version as version
from .version import (
    __version__ as __version__,
)
