//! The geofence, as PX4 has it (navigator's `geofence.cpp`): the fence list of the mission protocol
//! (`mission_type` FENCE) as polygons and circles, each an inclusion or an exclusion zone, and the
//! breach test the commander runs every tick.
//!
//! A polygon is a run of consecutive MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (or _EXCLUSION)
//! items whose param1 is the polygon's vertex count, rounded to the nearest whole number (halves
//! away from zero, as PX4) once it is known to be finite and in 0..=65535, and stored rounded
//! ([`stored_form`]); a circle is one
//! MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (or _EXCLUSION) item whose param1 is the radius in m. x and y
//! are latitude and longitude (degrees * 1e7) in a global frame; the altitude is not used. The
//! vehicle is inside when it is inside at least one inclusion zone (or there is none) and inside
//! no exclusion zone; horizontally only, on the local origin's tangent plane (PX4: the same test
//! on latitude and longitude).
//!
//! [`FenceBuilder`] checks the items as they arrive, so that an upload is refused at the first item
//! that is wrong (with the MISSION_ACK result of [`FenceError::result`]); a refused upload changes
//! nothing.

#![allow(deprecated)] // GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT: frames clients still send

use mavlink::dialects::common::{MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionResult};
use nalgebra::Vector3;
use thiserror::Error;

use crate::link::codec::LocalFrame;

/// Inside or outside is allowed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Zone {
    /// The vehicle must be inside (one of the inclusion zones).
    Inclusion,
    /// The vehicle must stay outside.
    Exclusion,
}

/// One fence shape; coordinates in degrees.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A polygon of at least 3 (latitude, longitude) vertices.
    Polygon {
        /// Inclusion or exclusion.
        zone: Zone,
        /// The vertices, in order.
        vertices: Vec<(f64, f64)>,
    },
    /// A circle around (latitude, longitude).
    Circle {
        /// Inclusion or exclusion.
        zone: Zone,
        /// The centre.
        center: (f64, f64),
        /// The radius, m (positive).
        radius_m: f64,
    },
}

/// Why a fence item or list is refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum FenceError {
    /// The command is not one of the four fence commands.
    #[error("fence item {seq}: {command:?} is not a fence item")]
    UnsupportedCommand {
        /// The item.
        seq: u16,
        /// Its command.
        command: MavCmd,
    },
    /// The frame is not a global one.
    #[error("fence item {seq}: frame {frame:?} is not global")]
    UnsupportedFrame {
        /// The item.
        seq: u16,
        /// Its frame.
        frame: MavFrame,
    },
    /// A polygon of fewer than 3 vertices.
    #[error("fence item {seq}: polygon of {count} vertices, at least 3")]
    TooFewVertices {
        /// The item.
        seq: u16,
        /// The vertex count param1 gives.
        count: u16,
    },
    /// A vertex count (param1) that is not finite, negative, or over 65535.
    #[error("fence item {seq}: vertex count {param1} is not a count")]
    BadVertexCount {
        /// The item.
        seq: u16,
        /// Its param1.
        param1: f32,
    },
    /// A vertex whose count differs from its polygon's, or a polygon cut short by another item or
    /// the end of the list.
    #[error("fence item {seq}: the polygon has {expected} vertices, {got} came")]
    VertexCountMismatch {
        /// The item where it showed.
        seq: u16,
        /// The polygon's vertex count.
        expected: u16,
        /// What came: the item's count, or the vertices before the polygon ended.
        got: u16,
    },
    /// A circle whose radius is not positive and finite.
    #[error("fence item {seq}: circle radius {radius} m")]
    BadRadius {
        /// The item.
        seq: u16,
        /// Its param1.
        radius: f32,
    },
    /// A latitude outside [-90, 90] degrees (or not a number, in a legacy MISSION_ITEM).
    #[error("fence item {seq}: latitude out of range")]
    BadLatitude {
        /// The item.
        seq: u16,
    },
    /// A longitude outside [-180, 180] degrees.
    #[error("fence item {seq}: longitude out of range")]
    BadLongitude {
        /// The item.
        seq: u16,
    },
    /// A non-finite altitude.
    #[error("fence item {seq}: altitude not finite")]
    BadAltitude {
        /// The item.
        seq: u16,
    },
}

impl FenceError {
    /// The MISSION_ACK result that refuses the upload: UNSUPPORTED for another command,
    /// UNSUPPORTED_FRAME, INVALID_PARAM1 for a bad vertex count (fewer than 3 included: PX4 checks
    /// the count before it uses it) or radius and for vertex counts that disagree,
    /// INVALID_PARAM5_X / 6_Y / 7 for coordinates.
    pub fn result(&self) -> MavMissionResult {
        use MavMissionResult::*;
        match self {
            Self::UnsupportedCommand { .. } => MAV_MISSION_UNSUPPORTED,
            Self::UnsupportedFrame { .. } => MAV_MISSION_UNSUPPORTED_FRAME,
            Self::TooFewVertices { .. }
            | Self::BadVertexCount { .. }
            | Self::VertexCountMismatch { .. }
            | Self::BadRadius { .. } => MAV_MISSION_INVALID_PARAM1,
            Self::BadLatitude { .. } => MAV_MISSION_INVALID_PARAM5_X,
            Self::BadLongitude { .. } => MAV_MISSION_INVALID_PARAM6_Y,
            Self::BadAltitude { .. } => MAV_MISSION_INVALID_PARAM7,
        }
    }
}

/// The fence: its shapes (none: no fence).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Geofence {
    shapes: Vec<Shape>,
}

impl Geofence {
    /// The fence the items make, or why they do not make one.
    pub fn from_items(items: &[MISSION_ITEM_INT_DATA]) -> Result<Self, FenceError> {
        let mut b = FenceBuilder::default();
        for item in items {
            b.push(item)?;
        }
        b.finish()
    }

    /// The shapes.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// Whether there is no fence.
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    /// Whether the sim ENU position `p_enu` breaks the fence: outside every inclusion zone (when
    /// there is one) or inside an exclusion zone. No fence is never breached.
    pub fn breached(&self, frame: &LocalFrame, p_enu: &Vector3<f64>) -> bool {
        let mut had_inclusion = false;
        let mut in_inclusion = false;
        for shape in &self.shapes {
            let (zone, inside) = match shape {
                Shape::Polygon { zone, vertices } => {
                    let xy: Vec<[f64; 2]> = vertices
                        .iter()
                        .map(|&(lat, lon)| frame.enu_xy_of_global(lat, lon))
                        .collect();
                    (*zone, inside_polygon(&xy, [p_enu.x, p_enu.y]))
                }
                Shape::Circle {
                    zone,
                    center,
                    radius_m,
                } => {
                    let c = frame.enu_xy_of_global(center.0, center.1);
                    let d = (p_enu.x - c[0]).hypot(p_enu.y - c[1]);
                    (*zone, d <= *radius_m)
                }
            };
            match zone {
                Zone::Exclusion if inside => return true,
                Zone::Exclusion => {}
                Zone::Inclusion => {
                    had_inclusion = true;
                    in_inclusion |= inside;
                }
            }
        }
        had_inclusion && !in_inclusion
    }
}

/// Even-odd ray casting, as PX4's `insidePolygon`.
fn inside_polygon(v: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let mut j = v.len().wrapping_sub(1);
    for i in 0..v.len() {
        let (a, b) = (v[i], v[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// The vertex count a polygon vertex's param1 gives: finite, rounded to the nearest whole number
/// (halves away from zero), in 0..=65535.
fn vertex_count(param1: f32) -> Option<u16> {
    let n = param1.round();
    (n.is_finite() && (0.0..=f32::from(u16::MAX)).contains(&n)).then_some(n as u16)
}

/// An accepted fence item as it is stored (and downloaded): a polygon vertex's param1 rounded to
/// its vertex count, as PX4 stores it; other items unchanged.
pub fn stored_form(item: &mut MISSION_ITEM_INT_DATA) {
    use MavCmd::*;
    if matches!(
        item.command,
        MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    ) && let Some(n) = vertex_count(item.param1)
    {
        item.param1 = f32::from(n);
    }
}

/// A polygon being collected.
#[derive(Debug, Clone)]
struct OpenPolygon {
    command: MavCmd,
    count: u16,
    vertices: Vec<(f64, f64)>,
}

/// Builds a [`Geofence`] from its items one at a time, refusing the first that is wrong.
#[derive(Debug, Clone, Default)]
pub struct FenceBuilder {
    shapes: Vec<Shape>,
    open: Option<OpenPolygon>,
    last_seq: u16,
}

fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}

impl FenceBuilder {
    /// Adds the next item (the mission protocol delivers them in sequence order).
    pub fn push(&mut self, item: &MISSION_ITEM_INT_DATA) -> Result<(), FenceError> {
        use MavCmd::*;
        let seq = item.seq;
        self.last_seq = seq;
        let zone = match item.command {
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION => {
                Zone::Inclusion
            }
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                Zone::Exclusion
            }
            command => return Err(FenceError::UnsupportedCommand { seq, command }),
        };
        if !is_global(item.frame) {
            return Err(FenceError::UnsupportedFrame {
                seq,
                frame: item.frame,
            });
        }
        if item.x.unsigned_abs() > 900_000_000 {
            return Err(FenceError::BadLatitude { seq });
        }
        if item.y.unsigned_abs() > 1_800_000_000 {
            return Err(FenceError::BadLongitude { seq });
        }
        if !item.z.is_finite() {
            return Err(FenceError::BadAltitude { seq });
        }
        let at = (f64::from(item.x) * 1e-7, f64::from(item.y) * 1e-7);
        let is_polygon = matches!(
            item.command,
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        );
        if !is_polygon {
            self.close_polygon(seq)?;
            let radius = item.param1;
            if !(radius.is_finite() && radius > 0.0) {
                return Err(FenceError::BadRadius { seq, radius });
            }
            self.shapes.push(Shape::Circle {
                zone,
                center: at,
                radius_m: f64::from(radius),
            });
            return Ok(());
        }
        let p1 = item.param1;
        let count = vertex_count(p1).ok_or(FenceError::BadVertexCount { seq, param1: p1 })?;
        if let Some(open) = &self.open
            && open.command != item.command
        {
            // Another kind of polygon before this one was complete.
            self.close_polygon(seq)?;
        }
        match &mut self.open {
            Some(open) if open.count != count => Err(FenceError::VertexCountMismatch {
                seq,
                expected: open.count,
                got: count,
            }),
            Some(open) => {
                open.vertices.push(at);
                if open.vertices.len() == usize::from(open.count) {
                    let vertices = std::mem::take(&mut open.vertices);
                    self.shapes.push(Shape::Polygon { zone, vertices });
                    self.open = None;
                }
                Ok(())
            }
            None if count < 3 => Err(FenceError::TooFewVertices { seq, count }),
            None => {
                self.open = Some(OpenPolygon {
                    command: item.command,
                    count,
                    vertices: vec![at],
                });
                Ok(())
            }
        }
    }

    /// A polygon still open when another shape (or the end) comes is cut short.
    fn close_polygon(&mut self, seq: u16) -> Result<(), FenceError> {
        match &self.open {
            Some(open) => Err(FenceError::VertexCountMismatch {
                seq,
                expected: open.count,
                got: u16::try_from(open.vertices.len()).unwrap_or(u16::MAX),
            }),
            None => Ok(()),
        }
    }

    /// The fence, once every item came: refused if the last polygon is incomplete.
    pub fn finish(mut self) -> Result<Geofence, FenceError> {
        self.close_polygon(self.last_seq)?;
        Ok(Geofence {
            shapes: std::mem::take(&mut self.shapes),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::GeoOrigin;
    use MavCmd::*;

    fn frame() -> LocalFrame {
        LocalFrame {
            origin_enu: Vector3::new(260.0, 0.0, 0.0),
            geo: GeoOrigin {
                lat_deg: 47.397742,
                lon_deg: 8.545594,
                alt_m: 488.0,
            },
        }
    }

    /// An item at local (north, east) m.
    fn item(
        seq: u16,
        command: MavCmd,
        param1: f32,
        north: f64,
        east: f64,
    ) -> MISSION_ITEM_INT_DATA {
        let (lat, lon, _) = frame().geo.to_global([north, east, 0.0]);
        MISSION_ITEM_INT_DATA {
            param1,
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            z: 0.0,
            seq,
            command,
            frame: MavFrame::MAV_FRAME_GLOBAL_INT,
            mission_type: mavlink::dialects::common::MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        }
    }

    /// A square of half-width `h` m about (0, 0) local, from seq `s`.
    fn square(s: u16, command: MavCmd, h: f64) -> Vec<MISSION_ITEM_INT_DATA> {
        [(h, h), (h, -h), (-h, -h), (-h, h)]
            .iter()
            .enumerate()
            .map(|(i, &(n, e))| item(s + i as u16, command, 4.0, n, e))
            .collect()
    }

    /// Sim ENU of local (north, east).
    fn at(north: f64, east: f64) -> Vector3<f64> {
        frame().position_enu(&Vector3::new(north, east, -5.0))
    }

    #[test]
    fn inclusion_polygon_and_exclusion_circle() {
        let mut items = square(0, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 50.0);
        items.push(item(4, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 10.0, 30.0, 0.0));
        let f = Geofence::from_items(&items).unwrap();
        assert_eq!(f.shapes().len(), 2);
        let fr = frame();
        assert!(!f.breached(&fr, &at(0.0, 0.0)));
        assert!(!f.breached(&fr, &at(-45.0, 45.0)));
        assert!(f.breached(&fr, &at(55.0, 0.0)), "north of the square");
        assert!(f.breached(&fr, &at(0.0, -60.0)), "west of the square");
        assert!(f.breached(&fr, &at(30.0, 5.0)), "in the exclusion circle");
        assert!(!f.breached(&fr, &at(30.0, 11.0)), "beside it");
        assert!(
            !Geofence::default().breached(&fr, &at(1e4, 0.0)),
            "no fence"
        );
    }

    #[test]
    fn inside_any_inclusion_zone_is_inside() {
        let mut items = vec![item(0, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 20.0, 0.0, 0.0)];
        items.push(item(
            1,
            MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            20.0,
            100.0,
            0.0,
        ));
        items.extend(square(2, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 5.0));
        let f = Geofence::from_items(&items).unwrap();
        let fr = frame();
        assert!(!f.breached(&fr, &at(100.0, 10.0)));
        assert!(!f.breached(&fr, &at(10.0, 10.0)));
        assert!(f.breached(&fr, &at(50.0, 0.0)), "between the circles");
        assert!(f.breached(&fr, &at(1.0, 1.0)), "in the exclusion square");
    }

    #[test]
    fn vertex_counts_round_to_the_nearest_and_are_stored_rounded() {
        let incl = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        for p1 in [3.5, 4.4, 4.0] {
            let mut s = square(0, incl, 10.0);
            for v in &mut s {
                v.param1 = p1;
            }
            let f = Geofence::from_items(&s).unwrap_or_else(|e| panic!("{p1}: {e}"));
            assert_eq!(f.shapes().len(), 1, "{p1}");
            for v in &mut s {
                stored_form(v);
                assert_eq!(v.param1, 4.0, "{p1}");
            }
        }
        // a circle's radius is stored as it came
        let mut c = item(0, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 2.5, 0.0, 0.0);
        stored_form(&mut c);
        assert_eq!(c.param1, 2.5);
    }

    #[test]
    fn bad_fences_are_refused_with_px4s_results() {
        use MavMissionResult::*;
        let incl = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        let result =
            |items: &[MISSION_ITEM_INT_DATA]| Geofence::from_items(items).map_err(|e| e.result());
        // Two vertices: refused as a bad count (PX4 checks the count before it uses it).
        let two = [item(0, incl, 2.0, 0.0, 0.0), item(1, incl, 2.0, 10.0, 0.0)];
        assert_eq!(result(&two), Err(MAV_MISSION_INVALID_PARAM1));
        // A polygon of 4 that ends after 3 (the list ends, or a circle comes).
        let mut short = square(0, incl, 10.0);
        short.pop();
        assert_eq!(result(&short), Err(MAV_MISSION_INVALID_PARAM1));
        short.push(item(3, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 5.0, 0.0, 0.0));
        assert_eq!(result(&short), Err(MAV_MISSION_INVALID_PARAM1));
        // Vertex counts that disagree.
        let mut mixed = square(0, incl, 10.0);
        mixed[2].param1 = 5.0;
        assert_eq!(result(&mixed), Err(MAV_MISSION_INVALID_PARAM1));
        // Inclusion vertices then exclusion vertices before the polygon closes.
        let mut kinds = square(0, incl, 10.0);
        kinds[3].command = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION;
        assert_eq!(result(&kinds), Err(MAV_MISSION_INVALID_PARAM1));
        // Vertex counts PX4's test_fence_upload refuses (on a square: 4.5 rounds to 5); NaN,
        // negative, infinite radius.
        for p1 in [
            4.5,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -1.0,
            -4.0,
            2.0,
            2.4,
            65.0,
            65536.0,
        ] {
            let mut s = square(0, incl, 10.0);
            s[0].param1 = p1;
            assert_eq!(result(&s), Err(MAV_MISSION_INVALID_PARAM1), "{p1}");
        }
        for r in [f32::NAN, 0.0, -1.0, f32::INFINITY] {
            let c = [item(0, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, r, 0.0, 0.0)];
            assert_eq!(result(&c), Err(MAV_MISSION_INVALID_PARAM1), "{r}");
        }
        // Coordinates out of range, a NaN altitude.
        let mut s = square(0, incl, 10.0);
        s[1].x = 900_000_001;
        assert_eq!(result(&s), Err(MAV_MISSION_INVALID_PARAM5_X));
        let mut s = square(0, incl, 10.0);
        s[1].y = -1_800_000_001;
        assert_eq!(result(&s), Err(MAV_MISSION_INVALID_PARAM6_Y));
        let mut s = square(0, incl, 10.0);
        s[2].z = f32::NAN;
        assert_eq!(result(&s), Err(MAV_MISSION_INVALID_PARAM7));
        // Not a fence command; not a global frame.
        let wp = [item(0, MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0)];
        assert_eq!(result(&wp), Err(MAV_MISSION_UNSUPPORTED));
        let mut s = square(0, incl, 10.0);
        s[0].frame = MavFrame::MAV_FRAME_LOCAL_NED;
        assert_eq!(result(&s), Err(MAV_MISSION_UNSUPPORTED_FRAME));
        // Two polygons back to back are two polygons.
        let mut two_squares = square(0, incl, 10.0);
        two_squares.extend(square(4, incl, 30.0));
        assert_eq!(
            Geofence::from_items(&two_squares).map(|f| f.shapes().len()),
            Ok(2)
        );
    }
}
