//! The simulated batteries, as PX4 SITL has them: up to [`MAX_BATTERIES`] instances configured by
//! PX4's `BAT1_*` / `BAT2_*` parameters (`BATn_SOURCE` -1 disables one; PX4's defaults: battery 1
//! on, battery 2 off), drained together by the thrust the vehicle uses and held at
//! `SIM_BAT_MIN_PCT` or more (PX4's battery simulator), full again after a simulation reset.
//!
//! Each enabled instance is one BATTERY_STATUS (`id` 0 for BAT1, 1 for BAT2, as PX4's mavlink
//! stream numbers them: battery id - 1) in the BATTERY_STATUS stream and on REQUEST_MESSAGE;
//! SYS_STATUS's battery fields come from the first enabled instance.
//!
//! External batteries, as PX4's `MavlinkReceiver::handle_message_battery_status`: a BATTERY_STATUS
//! from another component of this system (not from the autopilot itself, not from another system)
//! becomes a battery instance of its own per (component, id), reported by the autopilot under the
//! same `id` with what it sent (voltages, current, remaining, temperature, function); `id` 255 and
//! MAV_BATTERY_FUNCTION_PAYLOAD are ignored, and so is a new battery when every slot is taken (PX4's
//! battery_status has [`SLOTS`] instances, the onboard batteries included). A battery that has not
//! been heard of for [`EXTERNAL_TIMEOUT_S`] is no longer reported.

use mavlink::dialects::common::*;

use crate::params::Params;

/// BAT1 and BAT2.
pub const MAX_BATTERIES: usize = 2;
/// Battery instances in all, onboard and external (PX4's ORB_MULTI_MAX_INSTANCES).
pub const SLOTS: usize = 4;
/// Seconds after its last BATTERY_STATUS an external battery is dropped.
pub const EXTERNAL_TIMEOUT_S: f64 = 5.0;

/// The pack's drain: mAh per second at no thrust, and per unit of thrust fraction.
const DRAIN_IDLE_MAH_S: f64 = 2.0;
const DRAIN_THRUST_MAH_S: f64 = 20.0;

/// One battery as its BATTERY_STATUS reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// BATTERY_STATUS `id`: the instance, 0-based.
    pub id: u8,
    /// Cells in series.
    pub cells: u8,
    /// Pack voltage, V.
    pub voltage_v: f64,
    /// Remaining charge, 0..1.
    pub remaining: f64,
    /// Charge drawn since the start or the last reset, mAh.
    pub consumed_mah: f64,
}

/// What one battery reports: its BATTERY_STATUS and the pack voltage for SYS_STATUS.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The BATTERY_STATUS the autopilot sends for it.
    pub status: BATTERY_STATUS_DATA,
    /// Pack voltage, mV (UINT16_MAX: unknown).
    pub voltage_mv: u16,
}

#[derive(Debug, Clone)]
struct External {
    component: u8,
    status: BATTERY_STATUS_DATA,
    heard_s: f64,
}

/// The batteries' state: the charge each onboard one has given, and the external ones.
#[derive(Debug, Clone, Default)]
pub struct Batteries {
    consumed_mah: [f64; MAX_BATTERIES],
    external: Vec<External>,
}

struct Config {
    enabled: bool,
    cells: u8,
    v_empty: f64,
    v_charged: f64,
    capacity_mah: f64,
}

fn config(params: &Params, i: usize) -> Config {
    let p = |what: &str| format!("BAT{}_{what}", i + 1);
    let cells = params.get_i32(&p("N_CELLS")).unwrap_or(4).clamp(1, 14);
    let v_empty = params.f64_or(&p("V_EMPTY"), 3.5);
    let v_charged = params.f64_or(&p("V_CHARGED"), 4.2).max(v_empty);
    Config {
        enabled: params
            .get_i32(&p("SOURCE"))
            .unwrap_or(if i == 0 { 0 } else { -1 })
            >= 0,
        cells: cells as u8,
        v_empty,
        v_charged,
        capacity_mah: params.f64_or(&p("CAPACITY"), 5000.0).max(1.0),
    }
}

impl Batteries {
    /// Full batteries.
    pub fn new() -> Self {
        Self::default()
    }

    /// Full again (the simulation reset).
    pub fn reset(&mut self) {
        self.consumed_mah = [0.0; MAX_BATTERIES];
    }

    /// One tick of `dt` s at `thrust_frac` of the maximum collective thrust: the draw is shared
    /// equally by the enabled batteries, none drained below `SIM_BAT_MIN_PCT`.
    pub fn drain(&mut self, dt: f64, thrust_frac: f64, params: &Params) {
        let enabled: Vec<usize> = (0..MAX_BATTERIES)
            .filter(|&i| config(params, i).enabled)
            .collect();
        if enabled.is_empty() || !(dt.is_finite() && thrust_frac.is_finite()) {
            return;
        }
        let min = (params.f64_or("SIM_BAT_MIN_PCT", 50.0) / 100.0).clamp(0.0, 1.0);
        let draw = dt * (DRAIN_IDLE_MAH_S + DRAIN_THRUST_MAH_S * thrust_frac.max(0.0));
        let share = draw / enabled.len() as f64;
        for i in enabled {
            let cap = config(params, i).capacity_mah;
            self.consumed_mah[i] = (self.consumed_mah[i] + share).min(cap * (1.0 - min));
        }
    }

    /// A BATTERY_STATUS from `component` of this system at wall time `now_s` (the caller drops
    /// other systems' and the autopilot's own): a new or updated external battery, unless it is
    /// refused (id 255, a payload battery, no free slot). Returns whether it was taken.
    pub fn external(
        &mut self,
        component: u8,
        status: &BATTERY_STATUS_DATA,
        now_s: f64,
        params: &Params,
    ) -> bool {
        if status.id == u8::MAX
            || status.battery_function == MavBatteryFunction::MAV_BATTERY_FUNCTION_PAYLOAD
        {
            return false;
        }
        self.forget_stale(now_s);
        if let Some(e) = self
            .external
            .iter_mut()
            .find(|e| e.component == component && e.status.id == status.id)
        {
            e.status = status.clone();
            e.heard_s = now_s;
            return true;
        }
        let onboard = (0..MAX_BATTERIES)
            .filter(|&i| config(params, i).enabled)
            .count();
        if onboard + self.external.len() >= SLOTS {
            tracing::debug!(component, id = status.id, "external battery: no free slot");
            return false;
        }
        self.external.push(External {
            component,
            status: status.clone(),
            heard_s: now_s,
        });
        true
    }

    fn forget_stale(&mut self, now_s: f64) {
        self.external
            .retain(|e| now_s - e.heard_s <= EXTERNAL_TIMEOUT_S);
    }

    /// Every battery's report at wall time `now_s`: the onboard ones in instance order, then the
    /// external ones heard of within [`EXTERNAL_TIMEOUT_S`], in the order they came.
    pub fn reports(&self, params: &Params, now_s: f64) -> Vec<Report> {
        let mut out: Vec<Report> = self
            .readings(params)
            .iter()
            .map(|r| Report {
                status: r.status(),
                voltage_mv: (r.voltage_v * 1e3).clamp(0.0, 65_534.0) as u16,
            })
            .collect();
        for e in &self.external {
            if now_s - e.heard_s > EXTERNAL_TIMEOUT_S {
                continue;
            }
            let cells: Vec<u32> = e
                .status
                .voltages
                .iter()
                .take_while(|&&v| v != u16::MAX)
                .map(|&v| u32::from(v))
                .collect();
            let voltage_mv = if cells.is_empty() {
                u16::MAX
            } else {
                cells.iter().sum::<u32>().min(65_534) as u16
            };
            out.push(Report {
                status: e.status.clone(),
                voltage_mv,
            });
        }
        out
    }

    /// The enabled onboard batteries, in instance order.
    pub fn readings(&self, params: &Params) -> Vec<Reading> {
        (0..MAX_BATTERIES)
            .filter_map(|i| {
                let c = config(params, i);
                if !c.enabled {
                    return None;
                }
                let consumed = self.consumed_mah[i];
                let remaining = (1.0 - consumed / c.capacity_mah).clamp(0.0, 1.0);
                Some(Reading {
                    id: i as u8,
                    cells: c.cells,
                    voltage_v: f64::from(c.cells)
                        * (c.v_empty + (c.v_charged - c.v_empty) * remaining),
                    remaining,
                    consumed_mah: consumed,
                })
            })
            .collect()
    }
}

impl Reading {
    /// BATTERY_STATUS for this battery: per-cell voltages for its cells, the rest unknown.
    pub fn battery_status(&self) -> MavMessage {
        MavMessage::BATTERY_STATUS(self.status())
    }

    /// BATTERY_STATUS's fields for this battery.
    pub fn status(&self) -> BATTERY_STATUS_DATA {
        let mut voltages = [u16::MAX; 10];
        let cell_mv = (self.voltage_v / f64::from(self.cells) * 1e3) as u16;
        for c in voltages.iter_mut().take(usize::from(self.cells).min(10)) {
            *c = cell_mv;
        }
        let mut voltages_ext = [0u16; 4];
        for c in voltages_ext
            .iter_mut()
            .take(usize::from(self.cells).saturating_sub(10))
        {
            *c = cell_mv;
        }
        BATTERY_STATUS_DATA {
            current_consumed: self.consumed_mah as i32,
            energy_consumed: -1,
            temperature: i16::MAX,
            voltages,
            current_battery: -1,
            id: self.id,
            battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
            mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
            battery_remaining: (self.remaining * 100.0) as i8,
            time_remaining: 0,
            charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
            voltages_ext,
            mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
            fault_bitmask: MavBatteryFault::empty(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{ParamValue, vehicle_params};
    use gustpilot_sim::WindConfig;

    fn params() -> Params {
        Params::new(vehicle_params(0.42, &WindConfig::default()))
    }

    #[test]
    fn one_battery_by_default_full_then_draining_to_the_floor() {
        let p = params();
        let mut b = Batteries::new();
        let r = b.readings(&p);
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].id, r[0].remaining), (0, 1.0));
        assert!((r[0].voltage_v - 16.8).abs() < 1e-5, "{}", r[0].voltage_v);
        b.drain(10.0, 0.5, &p);
        let r = b.readings(&p);
        assert!((r[0].consumed_mah - 120.0).abs() < 1e-9, "{:?}", r[0]);
        for _ in 0..10_000 {
            b.drain(1.0, 1.0, &p);
        }
        let r = b.readings(&p);
        assert!(
            (r[0].remaining - 0.5).abs() < 1e-9,
            "held at SIM_BAT_MIN_PCT"
        );
        b.reset();
        assert_eq!(b.readings(&p)[0].remaining, 1.0);
    }

    #[test]
    fn two_batteries_share_the_draw_by_their_parameters() {
        let mut p = params();
        p.set("BAT2_SOURCE", ParamValue::I32(0)).unwrap();
        p.set("BAT2_N_CELLS", ParamValue::I32(6)).unwrap();
        p.set("BAT2_CAPACITY", ParamValue::F32(10_000.0)).unwrap();
        let mut b = Batteries::new();
        b.drain(10.0, 0.5, &p);
        let r = b.readings(&p);
        assert_eq!(r.iter().map(|r| r.id).collect::<Vec<_>>(), [0, 1]);
        assert!((r[0].consumed_mah - 60.0).abs() < 1e-9 && (r[1].consumed_mah - 60.0).abs() < 1e-9);
        assert!((r[0].remaining - (1.0 - 60.0 / 5000.0)).abs() < 1e-9);
        assert!((r[1].remaining - (1.0 - 60.0 / 10_000.0)).abs() < 1e-9);
        assert_eq!(r[1].cells, 6);
        let MavMessage::BATTERY_STATUS(s) = r[1].battery_status() else {
            panic!("not BATTERY_STATUS");
        };
        assert_eq!(s.id, 1);
        assert_eq!(s.voltages.iter().filter(|&&v| v != u16::MAX).count(), 6);
        // Battery 1 off: only battery 2 is reported.
        p.set("BAT1_SOURCE", ParamValue::I32(-1)).unwrap();
        let r = b.readings(&p);
        assert_eq!(r.iter().map(|r| r.id).collect::<Vec<_>>(), [1]);
    }

    fn external(id: u8, function: MavBatteryFunction, temperature: i16) -> BATTERY_STATUS_DATA {
        let mut voltages = [u16::MAX; 10];
        voltages[..4].fill(4000);
        BATTERY_STATUS_DATA {
            id,
            battery_function: function,
            temperature,
            voltages,
            battery_remaining: 80,
            ..Default::default()
        }
    }

    #[test]
    fn external_batteries_keep_their_ids_payloads_and_full_slots_are_refused() {
        use MavBatteryFunction::*;
        let p = params();
        let mut b = Batteries::new();
        assert!(!b.external(
            180,
            &external(122, MAV_BATTERY_FUNCTION_PAYLOAD, 2600),
            0.0,
            &p
        ));
        assert!(!b.external(
            180,
            &external(u8::MAX, MAV_BATTERY_FUNCTION_ALL, 0),
            0.0,
            &p
        ));
        assert!(b.external(180, &external(120, MAV_BATTERY_FUNCTION_ALL, 2600), 0.0, &p));
        assert!(b.external(
            180,
            &external(121, MAV_BATTERY_FUNCTION_ALL, i16::MAX),
            0.0,
            &p
        ));
        assert!(b.external(181, &external(120, MAV_BATTERY_FUNCTION_ALL, 100), 0.0, &p));
        // BAT1 and three external: the slots are full; an update of a known one still lands.
        assert!(!b.external(182, &external(5, MAV_BATTERY_FUNCTION_ALL, 0), 0.0, &p));
        assert!(b.external(180, &external(120, MAV_BATTERY_FUNCTION_ALL, 2700), 1.0, &p));
        let r = b.reports(&p, 1.0);
        let ids: Vec<(u8, i16)> = r
            .iter()
            .map(|r| (r.status.id, r.status.temperature))
            .collect();
        assert_eq!(
            ids,
            [(0, i16::MAX), (120, 2700), (121, i16::MAX), (120, 100)]
        );
        assert_eq!(r[1].voltage_mv, 16_000);
        // Silent for longer than the timeout: gone (the one updated at 1 s lasts longer).
        let r = b.reports(&p, EXTERNAL_TIMEOUT_S + 0.5);
        assert_eq!(r.iter().map(|r| r.status.id).collect::<Vec<_>>(), [0, 120]);
        assert_eq!(b.reports(&p, EXTERNAL_TIMEOUT_S + 2.0).len(), 1);
    }
}
