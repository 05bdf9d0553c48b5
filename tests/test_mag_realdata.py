"""The magnetometer fit on data accelcal did not make: ellipsoid_fit_python's hand-turned
magnetometer (tests/data/mag/ellipsoid_fit_python, MIT), against a direct algebraic
ellipsoid fit written out here (the method that project and Magneto's first step use)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from accelcal import AccelcalWarning
from accelcal.cli import run
from accelcal.mag import calibrate_mag

DATA = Path(__file__).parent / "data" / "mag" / "ellipsoid_fit_python" / "mag_out.txt"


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
