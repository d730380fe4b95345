"""Tests of tethered_ukf.magnetic against pygeomag itself and published field values."""

import datetime

import numpy as np
from pygeomag import decimal_year_from_date, GeoMag
import pytest

from tethered_ukf import magnetic

COF = {'WMM2010': 'wmm/WMM_2010.COF', 'WMM2015': 'wmm/WMM_2015.COF',
       'WMM2015v2': 'wmm/WMM_2015v2.COF', 'WMM2020': 'wmm/WMM_2020.COF',
       'WMM2025': 'wmm/WMM_2025.COF'}


@pytest.mark.parametrize('model, lat, lon, alt_m, year', [
    ('WMM2010', 37.41, -5.99, 0.0, 2012.5),       # Seville, the paper's site
    ('WMM2010', -33.87, 151.21, 120.0, 2010.0),   # Sydney, first day of the model
    ('WMM2015', 64.15, -21.94, 2500.0, 2019.99),  # Reykjavik, high latitude
    ('WMM2015v2', 0.0, 0.0, 0.0, 2017.0),
    ('WMM2020', 47.62, -122.35, 10000.0, 2023.75),
    ('WMM2025', -77.85, 166.67, 0.0, 2030.0),    # McMurdo, last day of the model
])
def test_matches_pygeomag_in_enu_tesla(model, lat, lon, alt_m, year):
    # pygeomag: x north, y east, z down, nT; altitude in km
    ref = GeoMag(coefficients_file=COF[model]).calculate(glat=lat, glon=lon,
                                                         alt=alt_m / 1000.0, time=year)
    b = magnetic.earth_field_enu(lat, lon, alt_m, year, model=model)
    assert b.shape == (3,)
    np.testing.assert_allclose(b, [ref.y * 1e-9, ref.x * 1e-9, -ref.z * 1e-9],
                               rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.linalg.norm(b), ref.f * 1e-9, rtol=1e-12)


def test_altitude_is_passed_in_km():
    # 10 km up the field is weaker by roughly (1 + h/R)^-3 ~ 0.5 %
    ground = magnetic.earth_field_enu(37.41, -5.99, 0.0, 2012.5)
    high = magnetic.earth_field_enu(37.41, -5.99, 10000.0, 2012.5)
    ratio = np.linalg.norm(high) / np.linalg.norm(ground)
    assert 0.993 < ratio < 0.997


def test_seville_2012_sanity():
    b = magnetic.earth_field_enu(37.41, -5.99, 0.0, 2012.5, model='WMM2010')
    east, north, up = b
    total_ut = np.linalg.norm(b) * 1e6
    inclination = np.degrees(np.arctan2(-up, np.hypot(east, north)))
    declination = np.degrees(np.arctan2(east, north))
    assert 43.0 < total_ut < 44.0
    assert 50.5 < inclination < 51.8          # field points down into the northern ground
    assert -3.0 < declination < -1.0          # a little west of north in 2012
    assert up < 0.0 and north > 0.0


def test_default_model_is_wmm2010():
    np.testing.assert_array_equal(magnetic.earth_field_enu(37.41, -5.99, 0.0, 2012.5),
                                  magnetic.earth_field_enu(37.41, -5.99, 0.0, 2012.5,
                                                           'WMM2010'))


def test_available_models_and_lifespans():
    models = magnetic.available_models()
    assert set(models) >= {'WMM2010', 'WMM2015', 'WMM2020', 'WMM2025'}
    assert magnetic.model_lifespan('WMM2010') == (2010.0, 2015.0)
    assert magnetic.model_lifespan('WMM2025') == (2025.0, 2030.0)
    for model in models:
        start, end = magnetic.model_lifespan(model)
        assert end - start == 5.0
        assert np.linalg.norm(magnetic.earth_field_enu(0.0, 0.0, 0.0, start + 1.0, model)) > 0


def test_unknown_model_is_a_clear_error():
    with pytest.raises(ValueError, match=r"unknown magnetic model 'IGRF13'.*WMM2010"):
        magnetic.earth_field_enu(37.41, -5.99, 0.0, 2012.5, model='IGRF13')


@pytest.mark.parametrize('year', [2009.99, 2015.01, 2030.0])
def test_date_outside_lifespan_names_model_and_span(year):
    with pytest.raises(ValueError, match=r'WMM2010 lifespan 2010 to 2015'):
        magnetic.earth_field_enu(37.41, -5.99, 0.0, year, model='WMM2010')


@pytest.mark.parametrize('kwargs', [{'latitude_deg': 91.0}, {'longitude_deg': -180.5},
                                    {'altitude_m': -2000.0}, {'latitude_deg': np.nan}])
def test_position_out_of_range(kwargs):
    args = {'latitude_deg': 37.41, 'longitude_deg': -5.99, 'altitude_m': 0.0,
            'decimal_year': 2012.5}
    args.update(kwargs)
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        magnetic.earth_field_enu(**args)


def test_geomag_objects_are_cached():
    magnetic.earth_field_enu(37.41, -5.99, 0.0, 2012.5)
    before = magnetic._geomag.cache_info()
    magnetic.earth_field_enu(40.0, -3.7, 600.0, 2013.0)
    after = magnetic._geomag.cache_info()
    assert after.misses == before.misses and after.hits > before.hits


@pytest.mark.parametrize('date', [datetime.date(2012, 7, 2), datetime.date(2011, 1, 1),
                                  datetime.date(2011, 12, 31), datetime.date(2024, 2, 29),
                                  datetime.datetime(2013, 5, 17, 0, 0)])
def test_decimal_year_matches_pygeomag(date):
    assert magnetic.decimal_year(date) == pytest.approx(decimal_year_from_date(date), abs=1e-12)


def test_decimal_year_strings_and_time_of_day():
    assert magnetic.decimal_year('2012-07-02') == 2012.5       # 183 of 366 days
    assert magnetic.decimal_year('2011-01-01T12:00:00') == pytest.approx(2011 + 0.5 / 365)
    aware = datetime.datetime(2011, 1, 1, 13, 0, tzinfo=datetime.timezone(
        datetime.timedelta(hours=1)))
    assert magnetic.decimal_year(aware) == pytest.approx(2011 + 0.5 / 365)
    with pytest.raises(ValueError, match='ISO 8601'):
        magnetic.decimal_year('2nd of July')
    with pytest.raises(TypeError):
        magnetic.decimal_year(2012.5)
