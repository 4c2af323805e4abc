"""Ray tracing of depth scenes: the depth and panel of every pixel of a camera or a rectified
camera, and the rendered image.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from epipolar.core.camera import CameraModel
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.stereo.rectification import Rectification
from epipolar.synth.boards import lighting
from epipolar.synth.options import RenderOptions, check_type
from epipolar.synth.rays import per_camera_cache, ray_map, sample_weights, unproject_in_threads
from epipolar.synth.scenes import (
    CENTRE_CACHE_SIZE,
    CHUNK_RAYS,
    DEFAULT_OPTIONS,
    DepthScene,
    texture,
)

__all__ = [
    "check_pose", "rectified_depth", "rectified_disparity", "rectified_panel_index", "render_scene",
    "scene_depth", "scene_panel_index",
]


class _Tracer:
    """The scene's panels, ready to intersect with rays from one viewpoint.

    Rays are given in a frame ``F`` (a camera frame) with ``F_from_scene`` rotation ``R``
    and the viewpoint (``F``'s origin) at ``origin`` in the scene frame. A ray ``r`` meets
    the point ``origin + lam * R.T @ r``; in frame F that point is ``lam * r``, so its z is
    ``lam * r[2]`` whatever the length of ``r``.
    """

    def __init__(self, scene: DepthScene, R: np.ndarray, origin: np.ndarray) -> None:
        self.scene = scene
        C = np.array([p.centre for p in scene.panels])
        N = np.array([p.normal for p in scene.panels])
        X = np.array([p.x_axis for p in scene.panels])
        Y = np.array([p.y_axis for p in scene.panels])
        rel = origin - C  # (P, 3) viewpoint relative to each centre
        self.num = -np.einsum("pk,pk->p", rel, N)  # lam = num / (ray . n)
        self.ou = np.einsum("pk,pk->p", rel, X)  # u = ou + lam * (ray . x)
        self.ov = np.einsum("pk,pk->p", rel, Y)
        self.hw = np.array([p.width_m / 2 for p in scene.panels])
        self.hh = np.array([p.height_m / 2 for p in scene.panels])
        # F-frame rays @ these = (ray . n), (ray . x), (ray . y) for every panel
        self.Mn, self.Mx, self.My = R @ N.T, R @ X.T, R @ Y.T
        self.P = len(scene.panels)

    def hit(self, rays: np.ndarray, *, uv: bool = False):
        """Nearest hit along (N, 3) rays: ``lam`` (N,) (inf on a miss) and panel ``index``
        (N,) (-1 on a miss); with ``uv`` also the hit's in-plane coordinates ``u``, ``v``
        (N,) (meaningless on a miss)."""
        dtype = rays.dtype
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            lam = self.num.astype(dtype) / _dots(rays, self.Mn)
            lam[~(lam > 0)] = np.inf  # behind the viewpoint, parallel, or NaN
            coords = []
            for M, o, half in ((self.Mx, self.ou, self.hw), (self.My, self.ov, self.hh)):
                w = _dots(rays, M)
                w *= lam
                w += o.astype(dtype)
                lam[~(np.abs(w) <= half.astype(dtype))] = np.inf
                coords.append(w)
        index = np.argmin(lam, axis=1) if self.P > 1 else np.zeros(len(rays), dtype=np.intp)
        rows = np.arange(len(rays))
        best = lam[rows, index]
        index[~np.isfinite(best)] = -1
        if not uv:
            return best, index
        return best, index, coords[0][rows, index], coords[1][rows, index]


def _dots(rays: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``rays @ M`` for (N, 3) rays and a (3, K) matrix, elementwise in the rays' dtype
    (BLAS gains nothing with an inner dimension of 3, and its threads stall on a busy machine)."""
    M = M.astype(rays.dtype)
    out = rays[:, 0:1] * M[0]
    out += rays[:, 1:2] * M[1]
    out += rays[:, 2:3] * M[2]
    return out


def _bilinear(weights: np.ndarray, a00: np.ndarray, a01: np.ndarray, a10: np.ndarray,
              a11: np.ndarray) -> np.ndarray:
    """(S, m): the (S, 4) corner weights applied to the four (m,) corner values."""
    out = weights[:, 0:1] * a00
    out += weights[:, 1:2] * a01
    out += weights[:, 2:3] * a10
    out += weights[:, 3:4] * a11
    return out


def _parallel(fn, items) -> list:
    """``[fn(item) for item in items]``, in a few threads: numpy releases the GIL in its
    heavy loops, so chunks of rays trace in parallel."""
    items = list(items)
    n_jobs = max(1, min(4, os.cpu_count() or 1, len(items)))
    if n_jobs == 1:
        return [fn(item) for item in items]
    with ThreadPoolExecutor(n_jobs) as pool:
        return list(pool.map(fn, items))


def check_pose(value: Pose | None, name: str) -> Pose:
    if value is None:
        return Pose.identity()
    return check_type(value, Pose, name)


def _tracer_for(scene: DepthScene, frame_from_scene: Pose) -> _Tracer:
    origin = -frame_from_scene.R.T @ frame_from_scene.t  # the viewpoint, scene frame
    return _Tracer(scene, frame_from_scene.R, origin)


def _trace_depth(tracer: _Tracer, rays: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z (N,) float64 (NaN on a miss or where not ``ok``) and panel index (N,) of (N, 3) rays."""
    z = np.full(len(rays), np.nan)
    index = np.full(len(rays), -1, dtype=np.int32)

    def chunk(start: int) -> None:
        r = rays[start : start + CHUNK_RAYS]
        lam, idx = tracer.hit(r)
        good = ok[start : start + CHUNK_RAYS] & (idx >= 0)
        z[start : start + CHUNK_RAYS][good] = lam[good] * r[good, 2]
        index[start : start + CHUNK_RAYS][good] = idx[good]

    _parallel(chunk, range(0, len(rays), CHUNK_RAYS))
    return z, index


@per_camera_cache(CENTRE_CACHE_SIZE)
def _centre_rays(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """(H*W, 3) float64 unit rays through the pixel centres (row by row) and (H*W,) validity: exact, not
    interpolated (cached)."""
    w, h = camera.image_size.cv
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = unproject_in_threads(camera, np.column_stack([xs.ravel(), ys.ravel()]))
    return rays, rays[:, 2] > 0


def _camera_trace(camera, scene, camera_from_scene) -> tuple[np.ndarray, np.ndarray]:
    check_type(camera, CameraModel, "camera")
    check_type(scene, DepthScene, "scene")
    pose = check_pose(camera_from_scene, "camera_from_scene")
    rays, ok = _centre_rays(camera)
    z, index = _trace_depth(_tracer_for(scene, pose), rays, ok)
    return z.reshape(camera.image_size.shape), index.reshape(camera.image_size.shape)


def scene_depth(camera: CameraModel, scene: DepthScene, *, camera_from_scene: Pose | None = None) -> np.ndarray:
    """Exact depth of the surface seen at each pixel centre.

    Parameters
    ----------
    camera : CameraModel
        Any lens model; its un-projection gives each pixel centre's ray.
    scene : DepthScene
    camera_from_scene : Pose, optional
        The scene in the camera frame, metres; default identity (the scene frame is this
        camera's frame).

    Returns
    -------
    (H, W) float32 ndarray
        z of the nearest hit in the camera frame (along its optical axis), metres; NaN
        where the ray hits nothing or cannot be un-projected (outside a fisheye's field).

    Raises
    ------
    InputError
        If an argument has the wrong type.
    """
    return _camera_trace(camera, scene, camera_from_scene)[0].astype(np.float32)


def scene_panel_index(camera: CameraModel, scene: DepthScene, *,
                      camera_from_scene: Pose | None = None) -> np.ndarray:
    """Which panel each pixel centre sees: (H, W) int32 index into ``scene.panels``, -1 for none.

    Arguments as for :func:`scene_depth`.
    """
    return _camera_trace(camera, scene, camera_from_scene)[1]


def _rect_trace(rect, scene, left_from_scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rectified-left rays (H*W, 3) (z = 1), their depth z (H*W,) and panel index (H*W,)."""
    check_type(rect, Rectification, "rect")
    check_type(scene, DepthScene, "scene")
    pose = check_pose(left_from_scene, "left_from_scene")
    if not rect.has_metric_depth:
        raise InputError("rect: this rectification has no metric frame (a Hartley rectification, or a NaN Q); "
                         "rectified depth needs a calibrated (Bouguet) rectification, from rectify_calibrated")
    w, h = rect.image_size.cv
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    pix = np.column_stack([xs.ravel(), ys.ravel(), np.ones(w * h)])
    rays = pix @ np.linalg.inv(rect.P1[:, :3]).T  # rectified-left frame, z = 1
    # rect_left_from_scene = R1 @ left_from_scene; the rectified camera sits at the left one's centre.
    rect_from_scene = Pose(rect.R1, np.zeros(3)) @ pose
    z, index = _trace_depth(_tracer_for(scene, rect_from_scene), rays, np.ones(len(rays), dtype=bool))
    return rays, z, index


def rectified_depth(rect: Rectification, scene: DepthScene, *, left_from_scene: Pose | None = None) -> np.ndarray:
    """Exact depth at each pixel centre of the rectified left image.

    The rectified left camera is the pinhole ``P1[:, :3]`` (no distortion) at the left
    camera's centre, turned by ``R1`` (``rect_left_from_left``). This is the depth a
    depth map from rectify -> disparity -> depth is compared with.

    Parameters
    ----------
    rect : Rectification
        A calibrated (Bouguet) rectification of the rig that sees the scene.
    scene : DepthScene
    left_from_scene : Pose, optional
        The scene in the (raw) left camera frame, metres; default identity.

    Returns
    -------
    (H, W) float32 ndarray
        ``rect.image_size``; z in the rectified left frame, metres; NaN where the ray hits
        nothing. Rectified pixels whose source lies outside the raw left image (possible
        with ``alpha > 0``) still get the depth along their ray.

    Raises
    ------
    InputError
        If an argument has the wrong type, or ``rect`` has no metric frame (Hartley).
    """
    _, z, _ = _rect_trace(rect, scene, left_from_scene)
    return z.reshape(rect.image_size.shape).astype(np.float32)


def rectified_disparity(rect: Rectification, scene: DepthScene, *,
                        left_from_scene: Pose | None = None) -> np.ndarray:
    """Exact disparity at each pixel centre of the rectified left image.

    ``d = x_left - x_right`` in rectified pixels (``y_left - y_right`` for a vertical rig),
    where the right position is the surface point projected by ``P2``; for a Bouguet
    rectification this is ``f * baseline / z``, positive in front of the rig.

    Parameters
    ----------
    rect, scene, left_from_scene
        As for :func:`rectified_depth`.

    Returns
    -------
    (H, W) float32 ndarray
        Disparity, pixels; NaN where the ray hits nothing.

    Raises
    ------
    InputError
        As :func:`rectified_depth`.
    """
    rays, z, _ = _rect_trace(rect, scene, left_from_scene)
    k = 1 if rect.vertical else 0
    good = np.isfinite(z)
    points = rays[good] * z[good, None]  # rectified-left frame, metres
    left = points @ rect.P1[:, :3].T + rect.P1[:, 3]
    right = points @ rect.P2[:, :3].T + rect.P2[:, 3]
    d = np.full(len(z), np.nan)
    d[good] = left[:, k] / left[:, 2] - right[:, k] / right[:, 2]
    return d.reshape(rect.image_size.shape).astype(np.float32)


def rectified_panel_index(rect: Rectification, scene: DepthScene, *,
                          left_from_scene: Pose | None = None) -> np.ndarray:
    """Which panel each rectified left pixel sees: (H, W) int32 index into ``scene.panels``, -1 for none.

    Arguments as for :func:`rectified_depth`.
    """
    _, _, index = _rect_trace(rect, scene, left_from_scene)
    return index.reshape(rect.image_size.shape)


def render_scene(camera: CameraModel, scene: DepthScene, *, camera_from_scene: Pose | None = None,
                 options: RenderOptions | None = None, rng: np.random.Generator | None = None,
                 color: bool = False) -> np.ndarray:
    """Render what ``camera`` sees of ``scene``.

    Every supersample of every pixel is a ray (the bilinear interpolation of the exact
    rays through the pixel's corners, as in :func:`epipolar.synth.boards.render_board`), traced
    to the nearest panel, where the texture is read exactly; the pixel is the mean of its
    samples (a box filter over its area).

    Parameters
    ----------
    camera : CameraModel
        Any lens model.
    scene : DepthScene
    camera_from_scene : Pose, optional
        The scene in the camera frame, metres; default identity.
    options : RenderOptions, optional
        ``supersample``, ``black_level``/``white_level`` (reflectance 0 and 1),
        ``lighting_gradient``, ``vignetting``, ``blur_sigma_px`` and ``noise_sigma`` apply,
        ``background`` does not. Every pixel is supersampled; ``adaptive`` (the default)
        searches all panels only for the samples of pixels near a panel's edge (a panel
        thinner than a pixel can be missed) and ``adaptive=False`` for every sample.
        Default ``RenderOptions(supersample=2)``.
    rng : numpy.random.Generator, optional
        Lighting direction and noise; None means a generator seeded with 0.
    color : bool
        False: grey (H, W). True: BGR (H, W, 3), the texture times each panel's ``tint``.

    Returns
    -------
    (H, W) or (H, W, 3) uint8 ndarray
        Rays that hit nothing see reflectance 0 (``black_level``); pixels whose ray cannot
        be un-projected (outside a fisheye's field) are 0.

    Raises
    ------
    InputError
        If an argument has the wrong type.
    """
    check_type(camera, CameraModel, "camera")
    check_type(scene, DepthScene, "scene")
    pose = check_pose(camera_from_scene, "camera_from_scene")
    options = DEFAULT_OPTIONS if options is None else check_type(options, RenderOptions, "options")
    if rng is None:
        rng = np.random.default_rng(0)
    check_type(rng, np.random.Generator, "rng")
    if not isinstance(color, (bool, np.bool_)):
        raise InputError(f"color: expected True or False, got {color!r}")

    w, h = camera.image_size.cv
    rays, ray_ok = ray_map(camera)
    pixel_ok = ray_ok[:-1, :-1] & ray_ok[1:, :-1] & ray_ok[:-1, 1:] & ray_ok[1:, 1:]
    tracer = _tracer_for(scene, pose)
    channels = 3 if color else 1
    s = options.supersample
    weights = sample_weights(s).astype(np.float32)

    # Which panel each pixel corner sees, and where. A pixel whose corners, and whose
    # neighbours' corners, all see the same panel sees only that panel: its samples need no
    # search, and their in-plane coordinates are the bilinear interpolation of its corners'
    # (the exact map is a ratio of two such interpolations whose denominator changes by
    # (1/f) tan(incidence), a fraction of a percent, across a pixel: the samples land
    # within about 0.001 px of where the exact map puts them).
    flat = rays.reshape(-1, 3)
    parts = _parallel(lambda i: tracer.hit(flat[i : i + CHUNK_RAYS], uv=True)[1:],
                      range(0, len(flat), CHUNK_RAYS))
    corner, corner_u, corner_v = (np.concatenate(a).reshape(h + 1, w + 1) for a in zip(*parts, strict=True))
    c00 = corner[:-1, :-1]
    mixed = (c00 != corner[:-1, 1:]) | (c00 != corner[1:, :-1]) | (c00 != corner[1:, 1:])
    mixed = cv2.dilate(mixed.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    label = np.where(mixed | (not options.adaptive), -2, c00)
    label[~pixel_ok] = -3

    refl: np.ndarray = np.zeros((h * w, channels), dtype=np.float32)
    tints = np.array([p.tint for p in scene.panels], dtype=np.float32)
    step = max(1, CHUNK_RAYS // (s * s))

    def shade(job: tuple[int, np.ndarray]) -> None:
        p, pix = job  # panel (-2: search every panel) and flat pixel indices
        r, c = np.divmod(pix, w)
        if p >= 0:  # one panel: interpolate the corners' in-plane coordinates
            panel = scene.panels[p]
            u, v = (_bilinear(weights, a[r, c], a[r, c + 1], a[r + 1, c], a[r + 1, c + 1])
                    for a in (corner_u, corner_v))  # (S, m)
            t = texture(panel.seed, panel.feature_m, u.ravel(), v.ravel()).reshape(s * s, -1).sum(axis=0)
            refl[pix] = t[:, None] * tints[p] if color else t[:, None]
            return
        corners = np.stack([rays[r, c], rays[r, c + 1], rays[r + 1, c], rays[r + 1, c + 1]], axis=1)
        samples = weights[:, 0, None] * corners[:, None, 0]  # (m, S, 3)
        for k in range(1, 4):
            samples += weights[:, k, None] * corners[:, None, k]
        samples = samples.reshape(-1, 3)
        _, index, u, v = tracer.hit(samples, uv=True)
        total = np.zeros((len(samples), channels), dtype=np.float32)
        for q in np.unique(index):
            if q < 0:
                continue
            sel = np.flatnonzero(index == q)
            panel = scene.panels[q]
            t = texture(panel.seed, panel.feature_m, u[sel], v[sel])
            total[sel] = t[:, None] * tints[q] if color else t[:, None]
        refl[pix] = total.reshape(len(pix), s * s, channels).sum(axis=1)

    jobs = []
    for p in [*range(len(scene.panels)), -2]:
        pix = np.flatnonzero(label.ravel() == p)
        jobs += [(p, pix[i : i + step]) for i in range(0, len(pix), step)]
    _parallel(shade, jobs)
    refl = refl.reshape(h, w, channels) / s**2

    grey = np.asarray(options.black_level + (options.white_level - options.black_level) * refl)
    light = lighting(camera, options, rng)
    if light is not None:
        grey *= light[:, :, None]
    if options.blur_sigma_px > 0:
        grey = cv2.GaussianBlur(grey, (0, 0), options.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        grey = grey.reshape(h, w, channels)
    if options.noise_sigma > 0:
        grey += rng.normal(0.0, options.noise_sigma, grey.shape).astype(np.float32)
    grey[~pixel_ok] = 0.0
    image = np.clip(np.rint(grey), 0, 255).astype(np.uint8)
    return image if color else image[:, :, 0]
