//! The local NED frame and geodetic coordinates, converted the way PX4 does it.
//!
//! PX4 maps between its local frame and latitude/longitude with an azimuthal equidistant projection
//! about a reference point on a sphere of radius 6 371 000 m (`lib/geo/geo.cpp`,
//! `MapProjection::project` / `reproject`, formerly `map_projection_project` / `_reproject`), and
//! takes the altitude as the reference altitude minus the local down coordinate. [`GeoOrigin`]
//! does the same in `f64` throughout (PX4 passes the local coordinates as `f32`), so that a
//! client that converts with PX4's formulas sees the positions this vehicle reports.

/// Earth radius of PX4's map projection (`CONSTANTS_RADIUS_OF_EARTH`), m.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The geodetic origin of the local NED frame: the point at local (0, 0, 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoOrigin {
    /// Latitude, degrees (WGS84, north positive).
    pub lat_deg: f64,
    /// Longitude, degrees (WGS84, east positive).
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
}

impl GeoOrigin {
    /// PX4 SITL's default home (Zurich, Irchel park): 47.397742 N, 8.545594 E, 488.0 m AMSL.
    pub const PX4_SITL: Self = Self {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_m: 488.0,
    };

    /// An origin at the given latitude and longitude (degrees) and altitude (m AMSL).
    pub const fn new(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self {
            lat_deg,
            lon_deg,
            alt_m,
        }
    }

    /// Local NED coordinates (north, east, down; m) of a geodetic position (degrees, m AMSL).
    ///
    /// PX4's `MapProjection::project`; down is `origin altitude - altitude`.
    pub fn to_local_ned(&self, lat_deg: f64, lon_deg: f64, alt_amsl_m: f64) -> [f64; 3] {
        let ref_lat = self.lat_deg.to_radians();
        let ref_lon = self.lon_deg.to_radians();
        let (ref_sin_lat, ref_cos_lat) = ref_lat.sin_cos();

        let lat = lat_deg.to_radians();
        let lon = lon_deg.to_radians();
        let (sin_lat, cos_lat) = lat.sin_cos();
        let d_lon = lon - ref_lon;
        let cos_d_lon = d_lon.cos();

        let arg = (ref_sin_lat * sin_lat + ref_cos_lat * cos_lat * cos_d_lon).clamp(-1.0, 1.0);
        let c = arg.acos();
        let k = if c.abs() > 0.0 { c / c.sin() } else { 1.0 };

        let north =
            k * (ref_cos_lat * sin_lat - ref_sin_lat * cos_lat * cos_d_lon) * EARTH_RADIUS_M;
        let east = k * cos_lat * d_lon.sin() * EARTH_RADIUS_M;
        let down = self.alt_m - alt_amsl_m;
        [north, east, down]
    }

    /// Geodetic position (latitude and longitude in degrees, altitude in m AMSL) of local NED
    /// coordinates (m).
    ///
    /// PX4's `MapProjection::reproject`; altitude is `origin altitude - down`.
    pub fn to_global(&self, ned: [f64; 3]) -> (f64, f64, f64) {
        let ref_lat = self.lat_deg.to_radians();
        let ref_lon = self.lon_deg.to_radians();
        let (ref_sin_lat, ref_cos_lat) = ref_lat.sin_cos();

        let x_rad = ned[0] / EARTH_RADIUS_M;
        let y_rad = ned[1] / EARTH_RADIUS_M;
        let c = x_rad.hypot(y_rad);
        let alt = self.alt_m - ned[2];

        if c.abs() > 0.0 {
            let (sin_c, cos_c) = c.sin_cos();
            let lat = (cos_c * ref_sin_lat + (x_rad * sin_c * ref_cos_lat) / c)
                .clamp(-1.0, 1.0)
                .asin();
            let lon = ref_lon
                + (y_rad * sin_c).atan2(c * ref_cos_lat * cos_c - x_rad * ref_sin_lat * sin_c);
            (lat.to_degrees(), lon.to_degrees(), alt)
        } else {
            (self.lat_deg, self.lon_deg, alt)
        }
    }
}

impl Default for GeoOrigin {
    /// [`GeoOrigin::PX4_SITL`].
    fn default() -> Self {
        Self::PX4_SITL
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn default_is_px4_sitl_home() {
        let o = GeoOrigin::default();
        assert_eq!(o.lat_deg, 47.397742);
        assert_eq!(o.lon_deg, 8.545594);
        assert_eq!(o.alt_m, 488.0);
    }

    #[test]
    fn origin_maps_to_zero() {
        let o = GeoOrigin::default();
        let ned = o.to_local_ned(o.lat_deg, o.lon_deg, o.alt_m);
        assert_eq!(ned, [0.0, 0.0, 0.0]);
        assert_eq!(
            o.to_global([0.0, 0.0, 0.0]),
            (o.lat_deg, o.lon_deg, o.alt_m)
        );
    }

    #[test]
    fn hundred_metres_north_is_about_0_000899_deg() {
        let o = GeoOrigin::default();
        let (lat, lon, alt) = o.to_global([100.0, 0.0, 0.0]);
        let dlat = lat - o.lat_deg;
        // 100 / 6371000 rad = 0.00089932 deg.
        assert!((dlat - 0.000_899_32).abs() < 1e-8, "dlat {dlat}");
        assert!((lon - o.lon_deg).abs() < 1e-12);
        assert_eq!(alt, o.alt_m);
    }

    #[test]
    fn east_is_plus_longitude_scaled_by_cos_lat() {
        let o = GeoOrigin::default();
        let (lat, lon, _) = o.to_global([0.0, 100.0, 0.0]);
        let dlon = lon - o.lon_deg;
        let expected = (100.0 / EARTH_RADIUS_M).to_degrees() / o.lat_deg.to_radians().cos();
        assert!(dlon > 0.0);
        assert!(
            (dlon - expected).abs() < 1e-8,
            "dlon {dlon} expected {expected}"
        );
        // Along a great circle heading east the latitude drops only by a hair (< 1 mm here).
        assert!((lat - o.lat_deg).abs() < 1e-8);
        let west = o.to_global([0.0, -100.0, 0.0]).1 - o.lon_deg;
        assert!(west < 0.0);
    }

    #[test]
    fn down_is_minus_altitude() {
        let o = GeoOrigin::default();
        let ned = o.to_local_ned(o.lat_deg, o.lon_deg, o.alt_m + 10.0);
        assert!((ned[2] + 10.0).abs() < 1e-12);
        let (_, _, alt) = o.to_global([0.0, 0.0, -3.0]);
        assert!((alt - 491.0).abs() < 1e-12);
    }

    #[test]
    fn project_matches_known_point() {
        // A point 0.001 deg north and 0.001 deg east of the SITL home: the projection is within
        // a few mm of the local-tangent-plane values R dlat and R dlon cos(lat).
        let o = GeoOrigin::default();
        let ned = o.to_local_ned(o.lat_deg + 0.001, o.lon_deg + 0.001, o.alt_m);
        let n = EARTH_RADIUS_M * 0.001_f64.to_radians();
        let e = n * (o.lat_deg + 0.0005).to_radians().cos();
        assert!((ned[0] - n).abs() < 0.01, "north {} vs {n}", ned[0]);
        assert!((ned[1] - e).abs() < 0.01, "east {} vs {e}", ned[1]);
    }

    #[test]
    fn round_trip_at_2_km_within_1_mm() {
        let o = GeoOrigin::default();
        for &(n, e, d) in &[
            (2000.0, 0.0, 0.0),
            (0.0, 2000.0, -50.0),
            (-1414.2, 1414.2, 10.0),
            (-2000.0, -2000.0, -100.0),
        ] {
            let (lat, lon, alt) = o.to_global([n, e, d]);
            let back = o.to_local_ned(lat, lon, alt);
            let err =
                ((back[0] - n).powi(2) + (back[1] - e).powi(2) + (back[2] - d).powi(2)).sqrt();
            assert!(err < 1e-3, "({n}, {e}, {d}) -> {back:?}, error {err} m");
        }
    }

    proptest! {
        #[test]
        fn round_trip_anywhere_near_any_origin(
            lat0 in -80.0f64..80.0,
            lon0 in -179.0f64..179.0,
            alt0 in -100.0f64..4000.0,
            n in -2000.0f64..2000.0,
            e in -2000.0f64..2000.0,
            d in -500.0f64..500.0,
        ) {
            let o = GeoOrigin::new(lat0, lon0, alt0);
            let (lat, lon, alt) = o.to_global([n, e, d]);
            let back = o.to_local_ned(lat, lon, alt);
            prop_assert!((back[0] - n).abs() < 1e-3);
            prop_assert!((back[1] - e).abs() < 1e-3);
            prop_assert!((back[2] - d).abs() < 1e-6);
            // North raises the latitude, east raises the longitude.
            if n > 1.0 { prop_assert!(lat > lat0); }
            if e > 1.0 { prop_assert!(lon > lon0); }
        }
    }
}
