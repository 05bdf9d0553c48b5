r"""The IMU's calibration: the accelerometer's, the gyroscope's and the magnetometer's, one
value, one JSON form.

.. math::

    f = M r + B, \qquad \omega = M_g r_g + B_g \;[+ G f], \qquad m = M_m r_m + B_m

`f` the calibrated specific force (`accelcal.model.Calibration`), :math:`\omega` the rates
in the calibrated accelerometer's axes (`accelcal.gyro.GyroCalibration`), `m` the field
(`accelcal.mag.MagCalibration`), in the accelerometer's axes too when its frame is
"accelerometer" (else symmetric, Magneto's and ArduPilot's form): the IMU has one frame.
A magnetometer calibrated alone is an IMU of that one sensor.

The file
--------
One JSON object: the accelerometer's fields at the top level, as `Calibration.to_dict`
writes them, so that every reader of an accelerometer calibration (`Calibration.load`,
older accelcal versions, the firmware exports) reads the file as it is; the gyroscope's
under ``gyroscope`` (`GyroCalibration.to_dict`) and the magnetometer's under
``magnetometer`` (`MagCalibration.to_dict`), which those readers ignore; a magnetometer
calibrated alone is a file of its section only. A fit's result adds its blocks beside them
(``uncertainty``, ``fit``, ``still``, ``provenance``; each sensor's ``uncertainty`` and
diagnostics in its section): `ImuCalibration.document` lays out the sections, so that a
calibration and a result are one form. Files of every earlier accelcal load: an
accelerometer calibration alone, or with its gyroscope section.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._errors import InputError
from ._hints import message_of
from .model import Calibration, calibration_document, calibration_file

if TYPE_CHECKING:
    from .gyro.model import GyroCalibration
    from .mag.model import MagCalibration

__all__ = ["ImuCalibration"]


@dataclass(frozen=True, eq=False)
class ImuCalibration:
    """An IMU's calibration: the accelerometer's and, when fitted, the gyroscope's and the
    magnetometer's.

    Parameters
    ----------
    accelerometer : Calibration, optional
        ``f = M raw + B``, the frame of the IMU; None for a magnetometer calibrated alone.
    gyroscope : GyroCalibration, optional
        ``w = Mg raw_g + Bg [+ G f]``, in the accelerometer's calibrated axes.
    magnetometer : MagCalibration, optional
        ``m = Mm raw_m + Bm``, in the accelerometer's axes (frame "accelerometer") or
        symmetric.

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

    accelerometer: Calibration | None
    gyroscope: GyroCalibration | None = None
    magnetometer: MagCalibration | None = None

    def __post_init__(self) -> None:
        from .gyro.model import GyroCalibration
        from .mag.model import MagCalibration

        for name, kind in (("accelerometer", Calibration), ("gyroscope", GyroCalibration),
                           ("magnetometer", MagCalibration)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise InputError(f"`{name}` must be a {kind.__name__} or None, got "
                                 f"{type(value).__name__}")
        if self.accelerometer is None and (self.gyroscope is not None
                                           or self.magnetometer is None):
            raise InputError("an IMU calibration needs its accelerometer's (the gyroscope's "
                             "frame), or a magnetometer's alone")

    # -- applying -------------------------------------------------------------------------
    def apply(self, acc: Any, gyro: Any = None, temperature: Any = None
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """Calibrated specific force and rates of raw samples (`field` gives the
        magnetometer's).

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
        if self.accelerometer is None:
            raise InputError("this calibration is a magnetometer's alone: apply it with "
                             "`field` (accelcal calibrate the accelerometer too for `apply`)")
        f = self.accelerometer.apply(acc, temperature)
        return f, None if gyro is None else self.rates(gyro, f)

    def field(self, mag: Any) -> np.ndarray:
        """Calibrated field ((n, 3), the magnetometer's output units) of raw magnetometer
        samples `mag` (n, 3)."""
        if self.magnetometer is None:
            raise InputError("this calibration has no magnetometer section: calibrate the "
                             "magnetometer too (accelcal calibrate with its mx, my, mz)")
        return self.magnetometer.apply(mag)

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
            assert self.accelerometer is not None  # a gyroscope has one
            force = np.asarray(specific_force) / (self.accelerometer.gravity or 1.0)
        return g.apply(gyro, force)

    # -- serialisation --------------------------------------------------------------------
    @staticmethod
    def document(accelerometer: dict[str, Any] | None,
                 gyroscope: dict[str, Any] | None = None,
                 magnetometer: dict[str, Any] | None = None) -> dict[str, Any]:
        """The JSON object of an IMU's file from its sections: the accelerometer's fields
        (a `Calibration`'s or a fit result's ``to_dict``; None: a magnetometer alone) with
        the gyroscope's and the magnetometer's (None: none) under ``gyroscope`` and
        ``magnetometer``; the one layout of calibrations and results alike.

        >>> list(ImuCalibration.document({"matrix": [], "offset": []}, {"matrix": []}))
        ['matrix', 'offset', 'gyroscope']
        >>> list(ImuCalibration.document(None, None, {"matrix": []}))
        ['magnetometer']
        """
        out = dict(accelerometer or {})
        for name, section in (("gyroscope", gyroscope), ("magnetometer", magnetometer)):
            if section is not None:
                out[name] = section
        return out

    def to_dict(self) -> dict[str, Any]:
        """The calibration file as a JSON-ready dictionary (see the module docstring)."""
        a, g, m = self.accelerometer, self.gyroscope, self.magnetometer
        return self.document(None if a is None else a.to_dict(),
                             None if g is None else g.to_dict(),
                             None if m is None else m.to_dict())

    @classmethod
    def from_dict(cls, d: Any) -> ImuCalibration:
        """Build from a calibration file's JSON object: the accelerometer from its fields
        (`Calibration.from_dict`; a file of a ``magnetometer`` section and no ``matrix`` is
        a magnetometer's alone), the gyroscope and the magnetometer from their sections when
        there are (their other keys, such as a fit's ``uncertainty``, ignored)."""
        mag = _magnetometer(d)
        alone = mag is not None and isinstance(d, dict) and "matrix" not in d
        return cls(None if alone else Calibration.from_dict(d), _gyroscope(d), mag)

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
    def load(cls, path: Any, *, accelerometer: bool = False) -> ImuCalibration:
        """Read a calibration JSON file, every error one line naming the file
        (`accelcal.model.calibration_file`); with `accelerometer`, a file of a magnetometer
        alone is refused (the caller applies the accelerometer's calibration)."""
        doc = calibration_file(path)
        try:
            imu = cls.from_dict(doc)
        except InputError as exc:
            raise InputError(f"{path}: " + message_of(exc)) from None
        if accelerometer and imu.accelerometer is None:
            raise InputError(f"{path}: holds a magnetometer's calibration alone, and this needs "
                             "the accelerometer's: give the calibration of accelcal calibrate "
                             "on a recording of the accelerometer (x, y, z)")
        return imu

    def allclose(self, other: ImuCalibration, *, rtol: float = 1e-9, atol: float = 1e-12
                 ) -> bool:
        """True when every sensor's matrix and offset agree (and both calibrations have
        the same sensors)."""
        a, b = self.accelerometer, other.accelerometer
        if (a is None) != (b is None) or (a is not None and not a.allclose(
                b, rtol=rtol, atol=atol)):
            return False
        for x, y in ((self.gyroscope, other.gyroscope),
                     (self.magnetometer, other.magnetometer)):
            if x is None or y is None:
                if x is not y:
                    return False
            elif not (np.allclose(x.matrix, y.matrix, rtol=rtol, atol=atol)
                      and np.allclose(x.offset, y.offset, rtol=rtol, atol=atol)):
                return False
        return True


def _gyroscope(doc: Any) -> GyroCalibration | None:
    """The `GyroCalibration` of a file's ``gyroscope`` section (None without one)."""
    from .gyro.model import GyroCalibration

    if not isinstance(doc, dict) or doc.get("gyroscope") is None:
        return None
    try:
        return GyroCalibration.from_dict(doc["gyroscope"])
    except InputError as exc:
        raise InputError("`gyroscope`: " + message_of(exc)) from None


def _magnetometer(doc: Any) -> MagCalibration | None:
    """The `MagCalibration` of a file's ``magnetometer`` section (None without one)."""
    from .mag.model import MagCalibration

    if not isinstance(doc, dict) or doc.get("magnetometer") is None:
        return None
    try:
        return MagCalibration.from_dict(doc["magnetometer"])
    except InputError as exc:
        raise InputError("`magnetometer`: " + message_of(exc)) from None
