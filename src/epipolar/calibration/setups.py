"""A camera, a rig and an array as values: what a file holds, loaded once, asked questions.

A calibration file holds a model and, when it came from a calibration, the record of how it was
made (views, residuals, standard deviations, verdict). Every stage asks a few questions of it:
the camera model, the image size, the rectification (computed once, when first needed), whether
its depth is in metres, the disparity range an imported data set carries. :class:`CameraSetup`,
:class:`StereoSetup` and :class:`ArraySetup` answer them, each in one place, so that no caller
resolves a tuple of optional parts again or branches on the kind of object it was given.

``epipolar.open_camera``, ``epipolar.open_rig`` and ``epipolar.open_array``
(:mod:`epipolar.io.setups`) read them from files; :func:`camera_setup` and :func:`stereo_setup`
make one from whatever a caller holds (a bare model, a calibration, a setup). This module is
the only one that looks at which kind of object it was given.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from epipolar.calibration.stereo_types import RigPoseUncertainty, StereoCalibration
from epipolar.calibration.types import MonoCalibration
from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.errors import InputError
from epipolar.stereo.rectification import Rectification, rectify_calibrated
from epipolar.stereo.rig import StereoRig

if TYPE_CHECKING:
    from epipolar.calibration.array_types import ArrayCalibration

__all__ = [
    "ArraySetup", "CameraLike", "CameraSetup", "RigLike", "StereoSetup", "array_calibration", "camera_model",
    "camera_setup", "mono_calibration", "stereo_setup",
]

_SIDES = ("left", "right")


@dataclass(frozen=True, eq=False, kw_only=True)
class CameraSetup:
    """One calibrated camera: its model, and its calibration record where the file has one.

    Attributes
    ----------
    camera : CameraModel
    calibration : MonoCalibration or None
        The record of the calibration (views, residuals, verdict); None for an imported or
        typed-in camera.
    source : str
        Where it came from (a file name), for messages; ``""`` when made in memory.
    """

    camera: CameraModel
    calibration: MonoCalibration | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.camera, CameraModel):
            raise InputError(f"camera: expected a CameraModel, got {type(self.camera).__name__}")
        if self.calibration is not None and not isinstance(self.calibration, MonoCalibration):
            raise InputError(f"calibration: expected a MonoCalibration, got {type(self.calibration).__name__}")

    @property
    def image_size(self) -> ImageSize:
        return self.camera.image_size

    @property
    def name(self) -> str:
        """The source for messages: the file name, else ``"camera"``."""
        return self.source or "camera"

    @property
    def saved(self) -> CameraModel | MonoCalibration:
        """What a camera file of this setup holds: the calibration when there is one, else the model."""
        return self.calibration if self.calibration is not None else self.camera

    def require_calibration(self) -> MonoCalibration:
        """The calibration record.

        Raises
        ------
        InputError
            For a camera without one (imported, typed in), naming its source.
        """
        if self.calibration is None:
            raise InputError(f"{self.name}: holds a camera model without its calibration record (imported or saved "
                             "from a CameraModel); calibrate it with 'epipolar calibrate' for the record")
        return self.calibration


@dataclass(frozen=True, eq=False, kw_only=True)
class StereoSetup:
    """A stereo rig with what its file says of it: rectification, calibration record, corrections.

    Attributes
    ----------
    rig : StereoRig
    calibration : StereoCalibration or None
        The record of the stereo calibration; None for an imported or bare rig.
    stored_rectification : Rectification or None
        The rectification the file holds (an imported rectified data set's, or a corrected
        rig's); for a calibration, its own. None when the file holds none.
    corrections : tuple of CorrectionRecord
        The corrections the file records (``epipolar check --fix``), oldest first.
    source : str
        Where it came from (a file name), for messages; ``""`` when made in memory.
    pose_uncertainty : RigPoseUncertainty or None
        The standard deviations of ``right_from_left`` another solve measured (a pair of an
        array: ``ArraySetup.rig``, ``epipolar extract-rig``); a calibration carries its own.
    """

    rig: StereoRig
    calibration: StereoCalibration | None = None
    stored_rectification: Rectification | None = None
    corrections: tuple[Any, ...] = ()  # CorrectionRecord: calibration.correction needs this module
    source: str = ""
    pose_uncertainty: RigPoseUncertainty | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.rig, StereoRig):
            raise InputError(f"rig: expected a StereoRig, got {type(self.rig).__name__}")
        if self.calibration is not None and not isinstance(self.calibration, StereoCalibration):
            raise InputError(f"calibration: expected a StereoCalibration, got {type(self.calibration).__name__}")
        rect = self.stored_rectification
        if rect is None and self.calibration is not None:
            object.__setattr__(self, "stored_rectification", self.calibration.rectification)
        elif rect is not None and not isinstance(rect, Rectification):
            raise InputError(f"rectification: expected a Rectification, got {type(rect).__name__}")
        object.__setattr__(self, "corrections", tuple(self.corrections))

    @functools.cached_property
    def rectification(self) -> Rectification:
        """The file's rectification, else Bouguet's (``alpha`` 0), computed once when first asked for."""
        if self.stored_rectification is not None:
            return self.stored_rectification
        return rectify_calibrated(self.rig)

    @property
    def left(self) -> CameraModel:
        return self.rig.left

    @property
    def right(self) -> CameraModel:
        return self.rig.right

    @property
    def image_size(self) -> ImageSize:
        """The size of the images the rig takes (both cameras'; see :func:`rectify_calibrated`)."""
        return self.rig.left.image_size

    @property
    def baseline_m(self) -> float:
        return self.rig.baseline_m

    @property
    def name(self) -> str:
        """The source for messages: the file name, else ``"rig"``."""
        return self.source or "rig"

    @property
    def has_metric_depth(self) -> bool:
        return self.rectification.has_metric_depth

    @property
    def given_disparity_range_px(self) -> tuple[float, float] | None:
        """The disparities an imported data set's scenes hold (lowest, highest), pixels; None otherwise."""
        return self.rectification.disparity_range_px

    @property
    def disparity_sigma_px(self) -> float | None:
        """The matching noise the calibration assumed, pixels; None without a record."""
        return None if self.calibration is None else self.calibration.disparity_sigma_px

    def require_metric(self) -> Rectification:
        """The rectification, when its ``Q`` gives metres.

        Raises
        ------
        InputError
            For an uncalibrated (Hartley) rectification, naming the file: one message for
            every command and function that needs depth.
        """
        return self.rectification.require_metric(self.name)

    def camera(self, side: str) -> CameraSetup:
        """The left or the right camera, with its own calibration record when the rig's has one.

        Raises
        ------
        InputError
            For a side other than ``left`` or ``right``.
        """
        side = str(side).lower()
        if side not in _SIDES:
            raise InputError(f"side: expected 'left' or 'right', got {side!r}")
        model = self.rig.left if side == "left" else self.rig.right
        mono = None
        if self.calibration is not None:
            mono = self.calibration.left_calibration if side == "left" else self.calibration.right_calibration
        return CameraSetup(camera=model, calibration=mono, source=f"{self.name} ({side})")

    def with_rig(self, rig: StereoRig, rectification: Rectification | None = None, *,
                 calibration: StereoCalibration | None = None) -> StereoSetup:
        """The same setup for another rig (a corrected one), its rectification given or recomputed."""
        return replace(self, rig=rig, calibration=calibration, stored_rectification=rectification)

    @property
    def saved(self) -> StereoRig | StereoCalibration:
        """What a rig file of this setup holds: the calibration when there is one, else the rig."""
        return self.calibration if self.calibration is not None else self.rig


@dataclass(frozen=True, eq=False, kw_only=True)
class ArraySetup:
    """A calibrated camera array: each camera, and the rig of any two.

    Attributes
    ----------
    calibration : ArrayCalibration
    source : str
        Where it came from (a file name), for messages.
    """

    calibration: ArrayCalibration
    source: str = ""
    _rigs: dict[tuple[str, str, float], StereoSetup] = field(default_factory=dict, repr=False, init=False)

    @property
    def names(self) -> list[str]:
        return self.calibration.names

    @property
    def name(self) -> str:
        return self.source or "array"

    def camera(self, name: str) -> CameraSetup:
        """The camera called ``name``, with its calibration record.

        Raises
        ------
        InputError
            If there is none, naming the cameras there are.
        """
        cam = self.calibration.camera(name)
        return CameraSetup(camera=cam.camera, calibration=cam.calibration, source=f"{self.name} ({name})")

    def rig(self, left: str, right: str, *, alpha: float = 0.0) -> StereoSetup:
        """The stereo setup of two of the cameras, rectified with ``alpha`` (computed once per pair).

        Raises
        ------
        InputError
            As :meth:`ArrayCalibration.rig`.
        """
        key = (left, right, float(alpha))
        if key not in self._rigs:
            rig = self.calibration.rig(left, right)
            self._rigs[key] = StereoSetup(rig=rig, stored_rectification=rectify_calibrated(rig, alpha=alpha),
                                          source=f"{self.name} ({left}, {right})",
                                          pose_uncertainty=self.calibration.rig_pose_uncertainty(left, right))
        return self._rigs[key]


#: What a function that needs one camera accepts.
CameraLike = CameraModel | MonoCalibration | CameraSetup

#: What a function that needs a stereo rig accepts.
RigLike = StereoRig | StereoCalibration | StereoSetup


def camera_setup(obj: CameraLike, what: str = "camera") -> CameraSetup:
    """A :class:`CameraSetup` of a camera model, a calibration or a setup; ``what`` names the argument.

    Raises
    ------
    InputError
        For anything else, naming what came.
    """
    if isinstance(obj, CameraSetup):
        return obj
    if isinstance(obj, MonoCalibration):
        return CameraSetup(camera=obj.camera, calibration=obj)
    if isinstance(obj, CameraModel):
        return CameraSetup(camera=obj)
    raise InputError(f"{what}: expected a CameraModel or a MonoCalibration, got {type(obj).__name__} (or a "
                     "CameraSetup, as epipolar.open_camera gives)")


def camera_model(obj: CameraLike, what: str = "camera") -> CameraModel:
    """The camera model of a model, a calibration or a setup (see :func:`camera_setup`)."""
    return camera_setup(obj, what).camera


def mono_calibration(obj: CameraLike, what: str = "camera") -> MonoCalibration | None:
    """The calibration record of a model (None), a calibration or a setup (see :func:`camera_setup`)."""
    return camera_setup(obj, what).calibration


def stereo_setup(obj: RigLike, *, rectification: Rectification | None = None,
                 calibration: StereoCalibration | None = None, what: str = "rig") -> StereoSetup:
    """A :class:`StereoSetup` of a rig, a stereo calibration or a setup; ``what`` names the argument.

    ``rectification`` and ``calibration`` complete a bare rig (as the keyword arguments of the
    older entry points did); a setup or a calibration already carries its own.

    Raises
    ------
    InputError
        For anything else, or a calibration given twice that disagrees.
    """
    if isinstance(obj, StereoSetup):
        if rectification is not None and rectification is not obj.stored_rectification:
            obj = replace(obj, stored_rectification=rectification)
        return obj
    if isinstance(obj, StereoCalibration):
        if calibration is not None and calibration is not obj:
            raise InputError(f"{what}: a StereoCalibration and another calibration were given; give one")
        return StereoSetup(rig=obj.rig, calibration=obj, stored_rectification=rectification or obj.rectification)
    if isinstance(obj, StereoRig):
        if calibration is not None and not isinstance(calibration, StereoCalibration):
            raise InputError(f"calibration: expected a StereoCalibration, got {type(calibration).__name__}")
        return StereoSetup(rig=obj, calibration=calibration,
                           stored_rectification=rectification if rectification is not None else (
                               calibration.rectification if calibration is not None else None))
    raise InputError(f"{what}: expected a StereoRig or a StereoCalibration, got {type(obj).__name__} (or a "
                     "StereoSetup, as epipolar.open_rig gives)")


def array_calibration(obj: ArrayCalibration | ArraySetup, what: str = "array") -> ArrayCalibration:
    """The array calibration of an :class:`ArraySetup` or of an ``ArrayCalibration``; ``what`` names the argument.

    Raises
    ------
    InputError
        For anything else, naming what came.
    """
    from epipolar.calibration.array_types import ArrayCalibration

    if isinstance(obj, ArraySetup):
        return obj.calibration
    if isinstance(obj, ArrayCalibration):
        return obj
    raise InputError(f"{what}: expected an ArrayCalibration, got {type(obj).__name__} (or an ArraySetup, as "
                     "epipolar.open_array gives)")
