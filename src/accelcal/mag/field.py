"""The local field from the World Magnetic Model (WMM), through pygeomag (the ``mag`` extra:
``pip install 'accelcal[mag]'``), imported only when a location is given."""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass
from typing import Any

from .._errors import InputError
from .._hints import Hint, hinted

__all__ = ["WmmField", "field_at"]


@dataclass(frozen=True)
class WmmField:
    """The field the World Magnetic Model gives at a place and date.

    Attributes
    ----------
    field_ut : float
        Total intensity, uT.
    dip_deg : float
        Inclination, degrees, positive downward.
    declination_deg : float
        Declination, degrees, positive east.
    field_sigma_ut, dip_sigma_deg : float
        The model's own 1-sigma (its error model; NaN outside its span).
    model : str
        The coefficients used ("WMM-2025", ...).
    """

    field_ut: float
    dip_deg: float
    declination_deg: float
    field_sigma_ut: float
    dip_sigma_deg: float
    model: str


def _location(location: Any) -> tuple[float, float, float]:
    try:
        values = [float(v) for v in location]
    except (TypeError, ValueError):
        raise InputError(f"a location is LAT,LON or LAT,LON,ALT_M (degrees, degrees, metres), "
                         f"got {location!r}") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise InputError(f"a location is LAT,LON or LAT,LON,ALT_M (degrees, degrees, metres), "
                         f"got {location!r}")
    lat, lon, alt = (*values, 0.0) if len(values) == 2 else values
    if not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 360.0:
        raise InputError(f"latitude must be within -90..90 and longitude -180..360 degrees, "
                         f"got {lat:g}, {lon:g}")
    if not -1000.0 <= alt <= 850_000.0:
        raise InputError(f"the altitude must be within -1000..850000 m (the model's span), "
                         f"got {alt:g}")
    return lat, (lon + 180.0) % 360.0 - 180.0, alt


def _date(date: Any) -> datetime.date:
    if date is None:
        return datetime.date.today()
    if isinstance(date, datetime.datetime):
        return date.date()
    if isinstance(date, datetime.date):
        return date
    try:
        return datetime.date.fromisoformat(str(date))
    except ValueError:
        raise InputError(f"a date is YYYY-MM-DD, got {date!r}") from None


def field_at(location: Any, date: Any = None) -> WmmField:
    """The World Magnetic Model's field at `location` ((lat, lon) or (lat, lon, alt_m),
    degrees and metres above the WGS-84 ellipsoid) on `date` (default today).

    The coefficients are the ones whose five-year span holds the date (pygeomag ships
    WMM-2010 to WMM-2025); a date outside every span is refused.

    Examples
    --------
    >>> f = field_at((52.0, 0.0), "2025-06-01")  # doctest: +SKIP
    >>> round(f.field_ut, 1), round(f.dip_deg, 1)  # doctest: +SKIP
    (49.2, 66.9)
    """
    lat, lon, alt = _location(location)
    day = _date(date)
    try:
        import pygeomag
    except ImportError:
        raise InputError(hinted("a field from a location needs the World Magnetic Model: pip "
                                "install 'accelcal[mag]' (pygeomag), or give the field "
                                "strength (", Hint("field", "48uT"), ")")) from None
    from pygeomag import GeoMag, decimal_year_from_date

    year = decimal_year_from_date(day)
    try:
        geo = GeoMag(base_year=datetime.datetime(day.year, day.month, day.day))
        lo, hi = geo.life_span
        if not lo <= year < hi:
            raise ValueError(f"{day} is outside the model's span {lo:g}-{hi:g}")
        res = geo.calculate(glat=lat, glon=lon, alt=alt / 1000.0, time=year)
    except (ValueError, OSError, FileNotFoundError, pygeomag.BlackoutZoneException) as exc:
        raise InputError(hinted(f"the World Magnetic Model has no field for {day} ({exc}); "
                                "give the field strength (", Hint("field", "48uT"),
                                ")")) from None
    try:
        unc = res.calculate_uncertainty()
        f_sig, i_sig = float(unc.f) / 1000.0, float(unc.i)
    except Exception:  # outside the error model's span
        f_sig, i_sig = float("nan"), float("nan")
    return WmmField(float(res.f) / 1000.0, float(res.i), float(res.d), f_sig, i_sig,
                    str(geo.model))
