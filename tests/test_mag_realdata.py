"""The magnetometer fit on data accelcal did not make (tests/data/mag, each set with its
licence and a README citing its origin), against a direct algebraic ellipsoid fit and a
plain geometric fit written out here: ellipsoid_fit_python's hand-turned magnetometer (MIT),
a QMC5883L turned by hand with its authors' own calibration (MagnetometerCalibration, MIT),
an accelerometer and magnetometer turned by hand (Magnetometer-and-Accelerometer-Calibration,
Apache-2.0), and VQF's IMU recording (MIT), which covers too little of the sphere."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from accelcal import AccelcalWarning
from accelcal.cli import run
from accelcal.mag import calibrate_mag

MAG = Path(__file__).parent / "data" / "mag"
DATA = MAG / "ellipsoid_fit_python" / "mag_out.txt"
QMC = MAG / "qmc5883l_dorveaux"
VQF = MAG / "vqf" / "imu_data.npz"
ACC_MAG = MAG / "ck_explorer_acc_mag" / "acc_mag_log.csv.gz"


def _algebraic_ellipsoid(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The general quadric through the points by linear least squares (a x^2 + b y^2 + c z^2
    + 2d xy + 2e xz + 2f yz + 2g x + 2h y + 2i z = 1): its centre and the map L with
    |L (x - centre)| = 1 on the ellipsoid."""
    px, py, pz = x.T
    d = np.column_stack([px * px, py * py, pz * pz, 2 * px * py, 2 * px * pz, 2 * py * pz,
                         2 * px, 2 * py, 2 * pz])
    v = np.linalg.lstsq(d, np.ones(len(x)), rcond=None)[0]
    a = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    centre = -np.linalg.solve(a, v[6:9])
    k = 1.0 + centre @ a @ centre
    w, q = np.linalg.eigh(a / k)
    return centre, q @ np.diag(np.sqrt(w)) @ q.T


def _geometric_ellipsoid(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plain geometric fit of the same model: least squares of |L (x - c)| - 1 over a
    symmetric L and c, from the algebraic fit, no weights and no robust loss."""
    from scipy.optimize import least_squares

    c0, l0 = _algebraic_ellipsoid(x)
    iu = np.triu_indices(3)

    def unpack(p):
        lmap = np.zeros((3, 3))
        lmap[iu] = p[:6]
        return p[6:], lmap + np.triu(lmap, 1).T

    def res(p):
        c, lmap = unpack(p)
        return np.linalg.norm((x - c) @ lmap.T, axis=1) - 1.0

    sol = least_squares(res, np.concatenate([l0[iu], c0]), method="lm")
    return unpack(sol.x)


def _fit():
    x = np.loadtxt(DATA)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        return x, calibrate_mag(x, raw_units="counts")


def test_it_fits_no_worse_than_a_direct_ellipsoid_fit():
    x, res = _fit()
    centre, lmap = _algebraic_ellipsoid(x)
    ref = np.linalg.norm((x - centre) @ lmap.T, axis=1)
    ref_pct = 100 * np.sqrt(np.mean((ref / np.mean(ref) - 1) ** 2))
    m = np.linalg.norm(res.apply(x), axis=1)
    ours_pct = 100 * np.sqrt(np.mean((m / np.mean(m) - 1) ** 2))
    assert ours_pct <= ref_pct * 1.001, (ours_pct, ref_pct)
    assert res.diagnostics.residual_pct < res.diagnostics.residual_before_pct / 10
    # the plain geometric fit of the same model puts the hard iron where accelcal does,
    # within its stated 1-sigma (the algebraic centre is biased: 3.3 counts off here)
    centre, _ = _geometric_ellipsoid(x)
    hard, sigma = res.calibration.hard_iron, res.uncertainty.hard_iron
    assert np.all(np.abs(hard - centre) < sigma), (hard, centre, sigma)


def test_the_command_line_calibrates_the_headerless_file(tmp_path, capsys):
    out = tmp_path / "mag.json"
    code = run(["calibrate", str(DATA), "--sensor", "magnetometer", "--mag-raw-units",
                "counts", "-o", str(out)])
    got = capsys.readouterr()
    assert code == 0, got.err
    assert "coverage: " in got.out and out.stat().st_size > 0


@pytest.mark.parametrize("keep", [0.3])
def test_a_cap_of_the_same_sensor_is_refused(keep):
    """The readings within a cone about one direction (a cap of this sphere) are refused."""
    from accelcal import InsufficientDataError

    x, res = _fit()
    u = res.apply(x)
    u /= np.linalg.norm(u, axis=1)[:, None]
    axis = u[np.argmax(u[:, 2])]
    cap = x[u @ axis > np.quantile(u @ axis, 1 - keep)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        with pytest.raises(InsufficientDataError, match="sections"):
            calibrate_mag(cap, raw_units="counts")


# ---------------------------------------------------------------------------------------
# A QMC5883L with its authors' calibration (tests/data/mag/qmc5883l_dorveaux)
# ---------------------------------------------------------------------------------------
def _spread_pct(m: np.ndarray) -> float:
    """RMS of the norms about their mean, percent of the mean."""
    n = np.linalg.norm(m, axis=1)
    return float(100 * np.sqrt(np.mean((n / np.mean(n) - 1) ** 2)))


def _qmc_samples() -> np.ndarray:
    """The readings the authors calibrated from: those after the initialisation time the
    file's second row gives (its first gives the rate), as their test script does."""
    with (QMC / "noisy_raw_data.csv").open() as f:
        fs = float(f.readline().split(",")[1])
        t_init = float(f.readline().split(",")[1])
    x = np.loadtxt(QMC / "noisy_raw_data.csv", delimiter=",", skiprows=3)
    return x[int(t_init * fs):]


@pytest.fixture(scope="module")
def qmc():
    x = _qmc_samples()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        return x, calibrate_mag(x, raw_units="counts")


def test_qmc5883l_fits_no_worse_than_a_direct_ellipsoid_fit(qmc):
    x, res = qmc
    centre, lmap = _algebraic_ellipsoid(x)
    ours = _spread_pct(res.apply(x))
    assert ours <= _spread_pct((x - centre) @ lmap.T) * 1.001
    assert res.diagnostics.coverage.sections == res.diagnostics.coverage.total
    # the geometric fit's hard iron within the stated 1-sigma (the algebraic one is 20 off)
    centre, _ = _geometric_ellipsoid(x)
    hard, sigma = res.calibration.hard_iron, res.uncertainty.hard_iron
    assert np.all(np.abs(hard - centre) < sigma), (hard, centre, sigma)


def test_qmc5883l_agrees_with_its_authors_calibration(qmc):
    """The authors' m = A raw + B (fitted to the unit sphere, A not symmetric): its zero,
    -A^-1 B, within 1 sigma of accelcal's hard iron, the symmetric factor of A (A without
    its rotation) within 1 sigma of accelcal's matrix once both give a mean |m| of 1, and a
    residual of |m| no smaller than accelcal's."""
    from scipy.linalg import polar

    x, res = qmc
    theta = np.loadtxt(QMC / "paramters_mag.csv")
    a, b = theta[:9].reshape(3, 3), theta[9:]
    cal, unc = res.calibration, res.uncertainty
    assert np.all(np.abs(cal.hard_iron + np.linalg.solve(a, b)) < unc.hard_iron)
    theirs = x @ a.T + b
    assert _spread_pct(res.apply(x)) <= _spread_pct(theirs) * 1.001
    _, p = polar(a)
    p /= np.mean(np.linalg.norm(theirs, axis=1))
    f = np.mean(np.linalg.norm(res.apply(x), axis=1))
    assert np.all(np.abs(cal.matrix / f - p) < unc.matrix / f), (cal.matrix / f, p)


def test_the_command_line_reads_the_qmc5883l_columns(qmc, tmp_path):
    """The same readings as a table of mx, my, mz alone (no time, no accelerometer): the
    command line finds the magnetometer by the names and writes the API's calibration."""
    x, res = qmc
    src, out = tmp_path / "qmc.csv", tmp_path / "qmc.json"
    np.savetxt(src, x, fmt="%d", delimiter=",", header="mx,my,mz", comments="")
    assert run(["calibrate", str(src), "--mag-raw-units", "counts", "-o", str(out)]) == 0
    got = json.loads(out.read_text())["magnetometer"]
    np.testing.assert_allclose(got["hard_iron"], res.calibration.hard_iron, rtol=1e-9)
    np.testing.assert_allclose(got["matrix"], res.calibration.matrix, rtol=1e-9)


@pytest.mark.parametrize("which", ["qmc5883l", "acc_mag"])
def test_the_halves_of_a_session_agree_within_a_few_stated_sigmas(which):
    """Residuals correlated over seconds (a sensor turned by hand, sampled fast) widen the
    stated sigma: the two halves of each session, each covering the sphere, put the hard
    iron within 4 of their combined sigmas (7 and 21 of them with independent samples)."""
    x = _qmc_samples() if which == "qmc5883l" else np.loadtxt(
        ACC_MAG, delimiter=",", skiprows=1)[:, 3:]
    half = len(x) // 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        a, b = (calibrate_mag(x[s], raw_units="counts" if which == "qmc5883l" else "G")
                for s in (slice(0, half), slice(half, None)))
    sd = np.hypot(a.uncertainty.hard_iron, b.uncertainty.hard_iron)
    z = (a.calibration.hard_iron - b.calibration.hard_iron) / sd
    assert np.all(np.abs(z) < 4.0), z


# ---------------------------------------------------------------------------------------
# VQF's IMU recording (tests/data/mag/vqf): a real cap, refused
# ---------------------------------------------------------------------------------------
def test_the_vqf_recording_is_refused_for_its_missing_plus_x():
    """Turned by hand but never with +x towards the field: the plain geometric fit puts
    every direction at least 60 degrees from +x (and within 25 degrees of the other five
    axis directions), and accelcal refuses, naming +x."""
    from accelcal import InsufficientDataError

    mag = np.load(VQF)["mag"].astype(float)
    centre, lmap = _geometric_ellipsoid(mag)
    u = (mag - centre) @ lmap.T
    u /= np.linalg.norm(u, axis=1)[:, None]
    assert u[:, 0].max() < np.cos(np.radians(60))
    assert np.all(np.concatenate([-u.min(axis=0), u.max(axis=0)[1:]]) > np.cos(np.radians(25)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        with pytest.raises(InsufficientDataError, match=r"sensor's \+x never pointed") as exc:
            calibrate_mag(mag, raw_units="uT")
    assert exc.value.reason == "coverage"


# ---------------------------------------------------------------------------------------
# An accelerometer and a magnetometer together (tests/data/mag/ck_explorer_acc_mag)
# ---------------------------------------------------------------------------------------
ACC_MAG_FS = 10.0  # the file has no time: an assumed rate, which only sets the still windows


@pytest.fixture(scope="module")
def acc_mag():
    from accelcal import calibrate

    d = np.loadtxt(ACC_MAG, delimiter=",", skiprows=1)
    acc, mag = d[:, :3], d[:, 3:]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        accel = calibrate(acc, fs=ACC_MAG_FS, raw_units="g")
        return (acc, mag, accel, calibrate_mag(mag, raw_units="G"),
                calibrate_mag(mag, accel=accel, raw_units="G"))


def test_acc_mag_fits_no_worse_than_a_direct_ellipsoid_fit(acc_mag):
    """The magnetometer alone: |m| no worse than the algebraic fit's; the hard iron the plain
    geometric fit's within the stated 1-sigma with the default Huber loss, and to 1 % of it
    with the same (linear) loss."""
    _, mag, _, alone, _ = acc_mag
    centre, lmap = _algebraic_ellipsoid(mag)
    assert _spread_pct(alone.apply(mag)) <= _spread_pct((mag - centre) @ lmap.T) * 1.001
    centre, _ = _geometric_ellipsoid(mag)
    sigma = alone.uncertainty.hard_iron
    assert np.all(np.abs(alone.calibration.hard_iron - centre) < sigma)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        plain = calibrate_mag(mag, raw_units="G", loss="linear")
    assert np.all(np.abs(plain.calibration.hard_iron - centre) < 0.01 * sigma)


def _dips(accel, acc: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The elevation of the mean field above the plane normal to the mean calibrated
    acceleration, over every still period, degrees."""
    f, st = accel.calibration.apply(acc), accel.still
    g = np.array([f[a:b].mean(axis=0) for a, b in zip(st.start, st.stop, strict=True)])
    h = np.array([m[a:b].mean(axis=0) for a, b in zip(st.start, st.stop, strict=True)])
    cos = np.sum(g * h, axis=1) / np.linalg.norm(g, axis=1) / np.linalg.norm(h, axis=1)
    return np.degrees(np.arcsin(cos))


def test_acc_mag_dip_stays_constant_in_the_accelerometers_axes(acc_mag):
    """In the accelerometer's axes the dip of every still period, computed here from the
    calibrated readings, scatters less than with the symmetric form (whose axes are turned
    from the accelerometer's), and their mean is accelcal's dip within its 1-sigma (with the
    sign turned: a still accelerometer reads up, and the dip is positive downward)."""
    acc, mag, accel, alone, res = acc_mag
    cal = res.calibration
    assert cal.frame == "accelerometer" and res.diagnostics.n_still == len(accel.still.start)
    ours, sym = _dips(accel, acc, cal.apply(mag)), _dips(accel, acc, alone.apply(mag))
    assert ours.std() < 0.95 * sym.std(), (ours.std(), sym.std())
    assert ours.std() < 2.0 and res.diagnostics.dip_rms_deg < 2.0
    assert abs(cal.dip_deg + ours.mean()) < cal.dip_sigma_deg, (cal.dip_deg, ours.mean())
    # the same magnetometer: its field as flat, hard iron the same within 1-sigma
    assert _spread_pct(cal.apply(mag)) <= _spread_pct(alone.apply(mag)) * 1.001
    assert np.all(np.abs(cal.hard_iron - alone.calibration.hard_iron)
                  < res.uncertainty.hard_iron)
