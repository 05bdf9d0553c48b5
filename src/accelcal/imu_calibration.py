r"""The IMU's calibration: the accelerometer's and the gyroscope's, one value, one JSON form.

.. math::

    f = M r + B, \qquad \omega = M_g r_g + B_g \;[+ G f]

`f` the calibrated specific force (`accelcal.model.Calibration`), :math:`\omega` the rates
in the calibrated accelerometer's axes (`accelcal.gyro.GyroCalibration`): the IMU has one
frame. The magnetometer, when accelcal fits one, joins as a third section.

The file
--------
One JSON object: the accelerometer's fields at the top level, as `Calibration.to_dict`
writes them, so that every reader of an accelerometer calibration (`Calibration.load`,
older accelcal versions, the firmware exports) reads the file as it is; the gyroscope's
under ``gyroscope`` (`GyroCalibration.to_dict`), which those readers ignore. A fit's result
adds its blocks beside them (``uncertainty``, ``fit``, ``still``, ``provenance``; the
gyroscope's ``uncertainty`` and ``diagnostics`` in its section): `ImuCalibration.document`
lays out both, so that a calibration and a result are one form. Files of every earlier accelcal
load: an accelerometer calibration alone (no gyroscope), or with its gyroscope section.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._errors import InputError
from .model import Calibration, calibration_document, calibration_file

if TYPE_CHECKING:
    from .gyro.model import GyroCalibration

__all__ = ["ImuCalibration"]


@dataclass(frozen=True, eq=False)
class ImuCalibration:
    """An IMU's calibration: the accelerometer's and, when fitted, the gyroscope's.

    Parameters
    ----------
    accelerometer : Calibration
        ``f = M raw + B``, the frame of the IMU.
    gyroscope : GyroCalibration, optional
        ``w = Mg raw_g + Bg [+ G f]``, in the accelerometer's calibrated axes.

    Examples
    --------
    >>> import numpy as np
    >>> from accelcal.gyro import GyroCalibration
    >>> imu = ImuCalibration(Calibration(np.eye(3) * 2, np.zeros(3), units="g"),
    ...                      GyroCalibration(np.eye(3) * 0.01, np.array([-0.1, 0.0, 0.0])))
    >>> f, w = imu.apply(np.array([[0.0, 0.0, 0.5]]), gyro=np.array([[10.0, 0.0, 5.0]]))
    >>> f.tolist(), w.tolist()
    ([[0.0, 0.0, 1.0]], [[0.0, 0.0, 0.05]])
    >>> back = ImuCalibration.from_json(imu.to_json())
    >>> back.gyroscope.offset.tolist(), Calibration.from_json(imu.to_json()).matrix[0].tolist()
    ([-0.1, 0.0, 0.0], [2.0, 0.0, 0.0])
    """

    accelerometer: Calibration
    gyroscope: GyroCalibration | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.accelerometer, Calibration):
            raise InputError("`accelerometer` must be a Calibration, got "
                             f"{type(self.accelerometer).__name__}")
        if self.gyroscope is not None:
            from .gyro.model import GyroCalibration

            if not isinstance(self.gyroscope, GyroCalibration):
                raise InputError("`gyroscope` must be a GyroCalibration or None, got "
                                 f"{type(self.gyroscope).__name__}")

    # -- applying -------------------------------------------------------------------------
    def apply(self, acc: Any, gyro: Any = None, temperature: Any = None
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """Calibrated specific force and rates of raw samples.

        Parameters
        ----------
        acc : (n, 3) array, raw units
        gyro : (n, 3) array, the gyroscope's raw units, optional
        temperature : (n,) array, degC, optional
            For an accelerometer calibration with temperature terms.

        Returns
        -------
        f : (n, 3) array, output units
        w : (n, 3) array, the gyroscope's output units, or None
            None without `gyro`; refused without a gyroscope calibration.
        """
        f = self.accelerometer.apply(acc, temperature)
        return f, None if gyro is None else self.rates(gyro, f)

    def rates(self, gyro: Any, specific_force: Any = None) -> np.ndarray:
        """Calibrated rates ((n, 3), output units) of raw gyroscope samples `gyro` (n, 3).

        `specific_force` is the calibrated acceleration of the same samples ((n, 3), the
        accelerometer's output units), used by g-sensitivity terms only (they take it in
        units of the calibration's gravity).
        """
        g = self.gyroscope
        if g is None:
            raise InputError("this calibration has no gyroscope section: calibrate the "
                             "gyroscope too (accelcal calibrate with its rates)")
        force = None
        if g.g_sensitivity is not None:
            if specific_force is None:
                raise InputError("the gyroscope calibration has g-sensitivity terms: pass "
                                 "the calibrated specific force of every sample")
            force = np.asarray(specific_force) / (self.accelerometer.gravity or 1.0)
        return g.apply(gyro, force)

    # -- serialisation --------------------------------------------------------------------
    @staticmethod
    def document(accelerometer: dict[str, Any], gyroscope: dict[str, Any] | None = None
                 ) -> dict[str, Any]:
        """The JSON object of an IMU's file from its sections: the accelerometer's fields
        (a `Calibration`'s or a fit result's ``to_dict``) with the gyroscope's (None: none)
        under ``gyroscope``; the one layout of calibrations and results alike.

        >>> list(ImuCalibration.document({"matrix": [], "offset": []}, {"matrix": []}))
        ['matrix', 'offset', 'gyroscope']
        """
        out = dict(accelerometer)
        if gyroscope is not None:
            out["gyroscope"] = gyroscope
        return out

    def to_dict(self) -> dict[str, Any]:
        """The calibration file as a JSON-ready dictionary (see the module docstring)."""
        g = None if self.gyroscope is None else self.gyroscope.to_dict()
        return self.document(self.accelerometer.to_dict(), g)

    @classmethod
    def from_dict(cls, d: Any) -> ImuCalibration:
        """Build from a calibration file's JSON object: the accelerometer from its fields
        (`Calibration.from_dict`), the gyroscope from its ``gyroscope`` section when there
        is one (its other keys, such as a fit's ``uncertainty``, ignored)."""
        return cls(Calibration.from_dict(d), _gyroscope(d))

    def to_json(self) -> str:
        """The calibration file's text (never NaN or infinity)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @classmethod
    def from_json(cls, text: str) -> ImuCalibration:
        """Parse a calibration file's text (`accelcal.model.calibration_document`)."""
        return cls.from_dict(calibration_document(text))

    def save(self, path: Any) -> None:
        """Write the calibration to `path` as JSON (atomically)."""
        from .io.files import atomic_write_text

        atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: Any) -> ImuCalibration:
        """Read a calibration JSON file, every error one line naming the file
        (`accelcal.model.calibration_file`)."""
        doc = calibration_file(path)
        try:
            return cls.from_dict(doc)
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from None

    def allclose(self, other: ImuCalibration, *, rtol: float = 1e-9, atol: float = 1e-12
                 ) -> bool:
        """True when both sensors' matrices and offsets agree (and both have a gyroscope
        or neither has)."""
        a, b = self.gyroscope, other.gyroscope
        if not self.accelerometer.allclose(other.accelerometer, rtol=rtol, atol=atol):
            return False
        if a is None or b is None:
            return a is b
        return bool(np.allclose(a.matrix, b.matrix, rtol=rtol, atol=atol)
                    and np.allclose(a.offset, b.offset, rtol=rtol, atol=atol))


def _gyroscope(doc: Any) -> GyroCalibration | None:
    """The `GyroCalibration` of a file's ``gyroscope`` section (None without one)."""
    from .gyro.model import GyroCalibration

    if not isinstance(doc, dict) or doc.get("gyroscope") is None:
        return None
    try:
        return GyroCalibration.from_dict(doc["gyroscope"])
    except InputError as exc:
        raise InputError(f"`gyroscope`: {exc}") from None
