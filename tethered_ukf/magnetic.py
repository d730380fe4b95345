"""
Local Earth magnetic field ``B0`` from the World Magnetic Model (paper eq. 51).

The paper takes ``B0`` from WMM2010 for the operating area (Seville). pygeomag ships the
WMM coefficient files; it returns the field as north (x), east (y) and down (z) components
in nT for an altitude in km. This module returns it in the package's frame and units:
ENU (``[east, north, up] = [y, x, -z]``) in Tesla, as sensor_msgs/MagneticField uses.
"""

from __future__ import annotations

import datetime
import functools
import math
import threading

import numpy as np
from pygeomag import GeoMag

__all__ = ['available_models', 'decimal_year', 'earth_field_enu', 'model_lifespan']

# model name -> coefficient file inside the pygeomag package
_MODEL_FILES = {
    'WMM2010': 'wmm/WMM_2010.COF',
    'WMM2015': 'wmm/WMM_2015.COF',
    'WMM2015v2': 'wmm/WMM_2015v2.COF',
    'WMM2020': 'wmm/WMM_2020.COF',
    'WMM2025': 'wmm/WMM_2025.COF',
}

# GeoMag.calculate fills per-instance work arrays, so one call at a time per instance
_LOCK = threading.Lock()

_NT_TO_T = 1e-9


def available_models() -> tuple[str, ...]:
    """Names accepted by :func:`earth_field_enu`, oldest first (e.g. ``'WMM2010'``)."""
    return tuple(_MODEL_FILES)


@functools.lru_cache(maxsize=None)
def _geomag(model: str) -> GeoMag:
    geomag = GeoMag(coefficients_file=_MODEL_FILES[model])
    geomag.life_span  # noqa: B018  loads the coefficients once, here, not on first use
    return geomag


def _check_model(model: str) -> str:
    if model not in _MODEL_FILES:
        raise ValueError(f'unknown magnetic model {model!r}; available: '
                         + ', '.join(_MODEL_FILES))
    return model


def model_lifespan(model: str = 'WMM2010') -> tuple[float, float]:
    """Return the ``(first, last)`` decimal years a WMM release is valid for (5 years)."""
    start, end = _geomag(_check_model(model)).life_span
    return float(start), float(end)


def decimal_year(date: datetime.date | str) -> float:
    """
    Convert a date to a decimal year, e.g. 2012-07-02 -> 2012.5.

    Parameters
    ----------
    date
        A ``datetime.date``/``datetime.datetime`` or an ISO 8601 string
        (``'2012-07-02'``, ``'2012-07-02T12:00:00'``). The time of day counts, so noon on
        1 January is half a day into the year.

    Returns
    -------
    The year plus the elapsed fraction of that year (leap years have 366 days).

    """
    if isinstance(date, str):
        text = date.strip()
        try:
            date = (datetime.datetime.fromisoformat(text) if 'T' in text or ' ' in text
                    else datetime.date.fromisoformat(text))
        except ValueError as exc:
            raise ValueError(f'not an ISO 8601 date: {text!r}') from exc
    if isinstance(date, datetime.datetime):
        if date.tzinfo is not None:
            date = date.astimezone(datetime.timezone.utc).replace(tzinfo=None)
        start = datetime.datetime(date.year, 1, 1)
        elapsed = (date - start).total_seconds()
    elif isinstance(date, datetime.date):
        elapsed = (date - datetime.date(date.year, 1, 1)).total_seconds()
    else:
        raise TypeError(f'expected a datetime.date or an ISO date string, got {date!r}')
    year_s = (datetime.date(date.year + 1, 1, 1) - datetime.date(date.year, 1, 1)).total_seconds()
    return date.year + elapsed / year_s


def earth_field_enu(latitude_deg: float, longitude_deg: float, altitude_m: float,
                    decimal_year: float, model: str = 'WMM2010') -> np.ndarray:
    """
    Return the main geomagnetic field ``B0`` in ENU, Tesla (paper eq. 51).

    Parameters
    ----------
    latitude_deg
        Geodetic latitude in degrees, north positive, in [-90, 90].
    longitude_deg
        Longitude in degrees, east positive, in [-180, 180].
    altitude_m
        Height above the WGS-84 ellipsoid in m (WMM accepts -1 km to 850 km).
    decimal_year
        Date as a decimal year (see :func:`decimal_year`), inside the
        model's 5-year lifespan.
    model
        One of :func:`available_models` (the paper uses ``'WMM2010'``).

    Returns
    -------
    (3,) array ``[east, north, up]`` in T (WMM's ``[y, x, -z]`` scaled by 1e-9).

    Raises
    ------
    ValueError
        Unknown model, a date outside the model's lifespan, or a position out of
        range.

    """
    _check_model(model)
    for name, value, low, high in (('latitude_deg', latitude_deg, -90.0, 90.0),
                                   ('longitude_deg', longitude_deg, -180.0, 180.0),
                                   ('altitude_m', altitude_m, -1000.0, 850000.0)):
        if not (math.isfinite(value) and low <= value <= high):
            raise ValueError(f'{name} = {value!r} is outside [{low:g}, {high:g}]')
    start, end = model_lifespan(model)
    if not (math.isfinite(decimal_year) and start <= decimal_year <= end):
        raise ValueError(f'decimal year {decimal_year!r} is outside the {model} lifespan '
                         f'{start:g} to {end:g}; choose a model valid for that date '
                         f'(available: {", ".join(_MODEL_FILES)})')
    with _LOCK:
        # pygeomag takes the altitude in km
        result = _geomag(model).calculate(glat=float(latitude_deg), glon=float(longitude_deg),
                                          alt=altitude_m / 1000.0, time=float(decimal_year))
    return np.array([result.y, result.x, -result.z]) * _NT_TO_T
