from . import devices as devices
from .devices import (
    apply_settings as apply_settings,
    available_cameras as available_cameras,
    CameraSettings as CameraSettings,
    DeviceSource as DeviceSource,
    DeviceStoppedError as DeviceStoppedError,
    open_capture_source as open_capture_source,
    source_fps as source_fps,
)
from . import frames as frames
from .frames import (
    Frame as Frame,
    ImageFilesSource as ImageFilesSource,
    open_source as open_source,
    Source as Source,
    VideoSource as VideoSource,
)
from . import images as images
from .images import (
    collect_images as collect_images,
    EXIF_ROTATION as EXIF_ROTATION,
    IMAGE_SUFFIXES as IMAGE_SUFFIXES,
    ImageRead as ImageRead,
    natural_key as natural_key,
    read_image as read_image,
)
from . import live as live
from .live import (
    FrameReader as FrameReader,
    is_device as is_device,
    single_reader as single_reader,
    stereo_reader as stereo_reader,
)
from . import pairs as pairs
from .pairs import (
    file_number as file_number,
    Inputs as Inputs,
    pair_files as pair_files,
    pair_side_by_side as pair_side_by_side,
    PairLayout as PairLayout,
    split_side_by_side as split_side_by_side,
    StereoPair as StereoPair,
)
from . import readers as readers
from .readers import (
    AcquiredPair as AcquiredPair,
    ArrayPairReader as ArrayPairReader,
    describe_spec as describe_spec,
    FilePairReader as FilePairReader,
    is_device_spec as is_device_spec,
    open_pairs as open_pairs,
    PairReader as PairReader,
    ReadAhead as ReadAhead,
    StreamPairReader as StreamPairReader,
    utc_ms as utc_ms,
)
from . import stereo as stereo
from .stereo import (
    SideBySideSource as SideBySideSource,
    StereoSource as StereoSource,
)
from . import videos as videos
from .videos import (
    extract_pairs as extract_pairs,
    FramePair as FramePair,
    pair_videos as pair_videos,
    VideoPairs as VideoPairs,
)
