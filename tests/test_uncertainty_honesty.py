"""Is the projection uncertainty honest? Recalibrate one fixed set of views under fresh corner noise, with the
whole pipeline (``calibrate_camera``: its own noise estimate from the residuals, its own frame), and check the
normalised actual errors against their reference distributions, with tolerances from those distributions.

The statistics (M trials, k free parameters):

- the parameter error ``b`` (intrinsics and the boards' frame) under the camera's covariance ``C``:
  ``sum bᵀ C⁻¹ b`` is chi-square with ``k M`` degrees of freedom;
- the 2-D projection error at the 16x12 cells under each cell's 2x2 covariance ``Σ``: ``eᵀ Σ⁻¹ e`` is
  chi-square with 2 degrees of freedom at every cell; the cells of one calibration are correlated (a few
  parameters drive them all), so the mean over cells and trials is checked against its own standard
  deviation, computed from the model (for ``e = J b``, ``Var(bᵀ A b) = 2 tr((A C)²)``);
- the actual worst error over the cells against the worst of draws from ``C``
  (``capture_sim.predicted_worst_draws``): its percentile is uniform, mean 1/2, standard deviation
  ``1 / sqrt(12 M)``.

The bands are 4 standard deviations wide. A covariance off by 1.5x in σ (2.25x in variance) moves the first
two statistics by a factor 2.25 and the third by about 0.2: the test checks that the same statistics, with
``C`` scaled by 1.5² either way, fall outside their bands. The parameter error has k = 15 degrees of freedom a
trial and resolves both directions; a calibration's error over the cells has only about 3 (a few parameter
directions carry it everywhere at once), so at 40 trials the cells and the worst resolve a σ stated 1.5x too
small (what an over-confident calibration would show) but not one stated 1.5x too large.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from epipolar.apps.capture_sim import actual_projection_vectors, predicted_worst_draws
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty import board_frame_motion, projection_covariance, projection_jacobian
from epipolar.calibration.uncertainty_types import DEFAULT_CELLS, cell_centres
from epipolar.core.camera import ImageSize, LensModel
from epipolar.core.errors import InputError
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.synth.boards import board_corners_px, random_board_poses
from epipolar.synth.cameras import demo_camera
from epipolar.targets.board import parse_board

BOARD = parse_board("chessboard:9x6:30mm")
TRIALS = 40
NOISE_PX = 0.1
Z = 4.0  # band half-width, standard deviations (two-sided 6e-5 under the model)


@pytest.fixture(scope="module")
def trials() -> dict:
    truth = demo_camera(LensModel.STANDARD, image_size=ImageSize(640, 480))
    poses = random_board_poses(truth, BOARD, 10, rng=np.random.default_rng(3))
    x, y = cell_centres(truth.image_size, DEFAULT_CELLS)
    gx, gy = np.meshgrid(x, y)
    q = np.column_stack([gx.ravel(), gy.ravel()])
    rng = np.random.default_rng(11)
    out: dict = {"chi_par": [], "k": [], "d2": [], "var_d2": [], "pct": [], "chi_par_scaled": [], "d2_scaled": [],
                 "pct_scaled": [], "noise": []}
    for _ in range(TRIALS):
        dets = []
        for k, p in enumerate(poses):
            ids, px = board_corners_px(truth, BOARD, p)
            dets.append(Detection(name=f"v{k:02d}", status=DetectionStatus.FOUND, image_size=truth.image_size, ids=ids,
                                  corners_px=px + rng.normal(0.0, NOISE_PX, px.shape)))
        cal = calibrate_camera(dets, BOARD, options=CalibrationOptions(holdout_folds=2))
        assert cal.camera.covariance is not None
        used = [poses[int(v.name[1:])] for v in cal.used_views]
        e = actual_projection_vectors(cal, truth, used, q)
        cam, C = cal.camera, cal.camera.covariance.matrix
        motion = board_frame_motion(cal, used)
        b = np.concatenate([[cam.fx - truth.fx, cam.fy - truth.fy, cam.cx - truth.cx, cam.cy - truth.cy],
                            cam.dist - truth.dist, motion.rvec.reshape(3), motion.t])
        free = np.diag(C) > 0
        Cf, bf = C[np.ix_(free, free)], b[free]
        J, ok = projection_jacobian(cam, q)
        ok &= np.all(np.isfinite(e), axis=1)
        Jf = J[ok][:, :, free]
        S_inv = np.linalg.inv(projection_covariance(cam, q[ok]))
        A = np.einsum("nij,njk,nkl->il", Jf.transpose(0, 2, 1), S_inv, Jf) / ok.sum()
        AC = A @ Cf
        worst = float(np.max(np.linalg.norm(e[ok], axis=1)))
        draws = predicted_worst_draws(cam, q[ok], rng=np.random.default_rng(len(out["pct"])))
        for scale, suffix in ((1.0, ""), (1.5, "_scaled"), (1 / 1.5, "_scaled")):
            chi = float(bf @ np.linalg.solve(Cf * scale**2, bf))
            d2 = float(np.mean(np.einsum("ni,nij,nj->n", e[ok], S_inv / scale**2, e[ok])))
            out["chi_par" + suffix].append(chi)
            out["d2" + suffix].append(d2)
            out["pct" + suffix].append(float(np.mean(draws * scale < worst)))
        out["k"].append(int(free.sum()))
        out["var_d2"].append(2.0 * float(np.trace(AC @ AC)))
        out["noise"].append(cal.camera.covariance.noise_px)
    return out


def _par_band(t: dict) -> tuple[float, float]:
    dof = int(np.sum(t["k"]))
    tail = stats.norm.sf(Z)
    return float(stats.chi2.ppf(tail, dof)), float(stats.chi2.isf(tail, dof))


def test_the_noise_estimate_is_the_simulated_noise(trials):
    """The residual RMS with its degrees of freedom (2N less every parameter): about 800 residuals each, so one
    estimate scatters by 1/sqrt(2 * 800) = 2.5 %."""
    noise = np.array(trials["noise"])
    assert abs(float(np.mean(noise)) / NOISE_PX - 1.0) < Z * 0.025 / np.sqrt(TRIALS)


def test_the_parameter_error_is_chi_square_under_the_covariance(trials):
    lo, hi = _par_band(trials)
    total = float(np.sum(trials["chi_par"]))
    assert lo < total < hi, (lo, total, hi)
    scaled = np.array(trials["chi_par_scaled"]).reshape(TRIALS, 2).sum(axis=0)  # C x 2.25, C / 2.25
    assert scaled[0] < lo and scaled[1] > hi  # the check would catch a covariance off by 1.5x


def test_the_projection_error_at_each_cell_is_chi_square_2(trials):
    mean = float(np.mean(trials["d2"]))
    sd = float(np.sqrt(np.sum(trials["var_d2"]))) / TRIALS
    assert abs(mean - 2.0) < Z * sd, (mean, sd)
    scaled = np.array(trials["d2_scaled"]).reshape(TRIALS, 2).mean(axis=0)
    assert scaled[1] > 2.0 + Z * sd  # σ stated 1.5x too small: caught


def test_the_actual_worst_falls_uniformly_among_the_predicted_worst(trials):
    """Each percentile is 200 draws' share below the actual worst: binomial scatter adds at most 1/(4 * 200) to
    the variance 1/12 of a uniform."""
    sd = float(np.sqrt((1 / 12 + 1 / 800) / TRIALS))
    mean = float(np.mean(trials["pct"]))
    assert abs(mean - 0.5) < Z * sd, (mean, sd)
    scaled = np.array(trials["pct_scaled"]).reshape(TRIALS, 2).mean(axis=0)  # draws x 1.5 (σ over-stated), / 1.5
    assert scaled[1] > 0.5 + Z * sd  # σ stated 1.5x too small: caught


def test_predicted_worst_draws_scale_with_the_covariance(trials):
    truth = demo_camera(LensModel.STANDARD, image_size=ImageSize(640, 480))
    poses = random_board_poses(truth, BOARD, 6, rng=np.random.default_rng(4))
    dets = []
    rng = np.random.default_rng(0)
    for k, p in enumerate(poses):
        ids, px = board_corners_px(truth, BOARD, p)
        dets.append(Detection(name=f"v{k}", status=DetectionStatus.FOUND, image_size=truth.image_size, ids=ids,
                              corners_px=px + rng.normal(0.0, NOISE_PX, px.shape)))
    cam = calibrate_camera(dets, BOARD, options=CalibrationOptions(holdout_folds=2)).camera
    assert cam.covariance is not None
    q = np.array([[10.0, 10.0], [320.0, 240.0], [630.0, 470.0]])
    a = predicted_worst_draws(cam, q, rng=np.random.default_rng(1))
    doubled = dataclasses.replace(cam, covariance=dataclasses.replace(cam.covariance,
                                                                      matrix=4.0 * cam.covariance.matrix))
    b = predicted_worst_draws(doubled, q, rng=np.random.default_rng(1))
    np.testing.assert_allclose(b, 2.0 * a, rtol=1e-9)
    assert a.shape == (200,) and np.all(a > 0)
    with pytest.raises(InputError, match="no calibration record"):
        predicted_worst_draws(dataclasses.replace(cam, covariance=None), q, rng=np.random.default_rng(1))
