//! The simulation: configuration, the immutable model built from it, the vehicle state, and stepping.

use std::sync::Arc;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::airframe::{Airframe, MAX_ROTORS, finite, positive};
use crate::controller::{AttitudeCommand, AttitudeController, ControllerConfig};
use crate::error::{ConfigError, SimError};
use crate::faults::{FaultConfig, ScheduledFault, valid_efficiency};
use crate::wind::dryden::DrydenState;
use crate::wind::field::WindField;
use crate::wind::{GustState, WindConfig, WindModel};

/// Flat ground at z = 0 (ENU).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    /// Whether the ground exists (without it the vehicle falls forever).
    pub enabled: bool,
    /// Height of the body origin above the ground when the vehicle stands on its landing gear, m.
    pub contact_height_m: f64,
    /// Touching down faster than this (vertical speed, m/s) is a crash.
    pub crash_speed_m_s: f64,
    /// Touching down tilted more than this (angle between body z and world z, degrees) is a crash.
    pub crash_tilt_deg: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            contact_height_m: 0.0,
            crash_speed_m_s: 2.0,
            crash_tilt_deg: 45.0,
        }
    }
}

/// Everything that defines a simulation. Every field has the RotorS Firefly default, so an empty TOML
/// document is a valid config. See `config/sim.example.toml` in the repository.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Physics step, s. Must divide the controller period. Default 0.005 (RotorS's hemicyl world: 0.01).
    pub physics_dt_s: f64,
    /// Gravitational acceleration, m/s^2 (RotorS world: 9.8).
    pub gravity_m_s2: f64,
    /// The airframe.
    pub airframe: Airframe,
    /// The low-level attitude controller.
    pub controller: ControllerConfig,
    /// The ground.
    pub ground: GroundConfig,
    /// The wind.
    pub wind: WindConfig,
    /// A motor fault scheduled in every episode; the default: none.
    #[serde(skip_serializing_if = "FaultConfig::is_none")]
    pub faults: FaultConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            physics_dt_s: 0.005,
            gravity_m_s2: 9.8,
            airframe: Airframe::default(),
            controller: ControllerConfig::default(),
            ground: GroundConfig::default(),
            wind: WindConfig::default(),
            faults: FaultConfig::default(),
        }
    }
}

impl SimConfig {
    /// Parses and validates a TOML document; absent fields take their defaults.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: SimConfig = toml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("physics_dt_s", self.physics_dt_s)?;
        positive("gravity_m_s2", self.gravity_m_s2)?;
        self.airframe.validate()?;
        self.controller.validate()?;
        self.substeps()?;
        finite("ground.contact_height_m", self.ground.contact_height_m)?;
        positive("ground.crash_speed_m_s", self.ground.crash_speed_m_s)?;
        positive("ground.crash_tilt_deg", self.ground.crash_tilt_deg)?;
        self.faults.validate(self.airframe.rotors.len())?;
        self.wind.validate()
    }

    /// Physics steps per controller tick.
    fn substeps(&self) -> Result<u32, ConfigError> {
        let ratio = 1.0 / (self.controller.rate_hz * self.physics_dt_s);
        let n = ratio.round();
        if n < 1.0 || (ratio - n).abs() > 1e-6 * n {
            return Err(ConfigError::invalid(
                "physics_dt_s",
                format!(
                    "{} s does not divide the controller period {} s",
                    self.physics_dt_s,
                    1.0 / self.controller.rate_hz
                ),
            ));
        }
        Ok(n as u32)
    }
}

/// The validated, immutable model: parameters and everything precomputed from them. Share it between
/// simulations with an `Arc` (the wind field is large).
#[derive(Debug, Clone)]
pub struct SimModel {
    config: SimConfig,
    controller: AttitudeController,
    wind: WindModel,
    substeps: u32,
    dt: f64,
    period: f64,
    n: usize,
    rotor_pos: [Vector3<f64>; MAX_ROTORS],
    spin: [f64; MAX_ROTORS],
    inertia: Vector3<f64>,
    /// Motor decay factors exp(-s/tau) for s = dt/2 and dt, speeding up and slowing down.
    decay_up: [f64; 2],
    decay_down: [f64; 2],
    crash_tilt_cos: f64,
}

impl SimModel {
    /// Validates `config`, loads its wind field and builds the controller.
    pub fn new(config: &SimConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let wind = WindModel::new(&config.wind)?;
        Self::build(config, wind)
    }

    /// Like [`SimModel::new`] with an already loaded wind field (ignores `config.wind.field`).
    pub fn with_field(
        config: &SimConfig,
        field: Option<Arc<WindField>>,
    ) -> Result<Self, ConfigError> {
        config.validate()?;
        let wind = WindModel::with_field(&config.wind, field)?;
        Self::build(config, wind)
    }

    fn build(config: &SimConfig, wind: WindModel) -> Result<Self, ConfigError> {
        let af = &config.airframe;
        let controller = AttitudeController::new(af, &config.controller)?;
        let mut rotor_pos = [Vector3::zeros(); MAX_ROTORS];
        let mut spin = [0.0; MAX_ROTORS];
        for i in 0..af.rotors.len() {
            rotor_pos[i] = Vector3::from(af.rotor_position_flu(i));
            spin[i] = af.rotors[i].spin.sign();
        }
        let dt = config.physics_dt_s;
        let substeps = config.substeps()?;
        let decay = |tau: f64| [(-0.5 * dt / tau).exp(), (-dt / tau).exp()];
        Ok(Self {
            controller,
            wind,
            substeps,
            dt,
            period: dt * substeps as f64,
            n: af.rotors.len(),
            rotor_pos,
            spin,
            inertia: Vector3::from(af.inertia_kg_m2),
            decay_up: decay(af.time_constant_up_s),
            decay_down: decay(af.time_constant_down_s),
            crash_tilt_cos: config.ground.crash_tilt_deg.to_radians().cos(),
            config: config.clone(),
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The wind model.
    pub fn wind(&self) -> &WindModel {
        &self.wind
    }

    /// The low-level controller.
    pub fn controller(&self) -> &AttitudeController {
        &self.controller
    }

    /// Controller period, s.
    pub fn control_period_s(&self) -> f64 {
        self.period
    }

    /// Physics step, s.
    pub fn physics_dt_s(&self) -> f64 {
        self.dt
    }

    /// The command that holds a level hover in calm air: thrust = m g.
    pub fn hover_command(&self) -> AttitudeCommand {
        AttitudeCommand {
            thrust_n: self.config.airframe.mass_kg * self.config.gravity_m_s2,
            ..Default::default()
        }
    }
}

/// How the rotors spin at reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RotorStart {
    /// Spinning at the hover speed (an episode that starts in the air).
    #[default]
    Hover,
    /// Stopped.
    Stopped,
}

/// Where and how an episode starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialState {
    /// Body origin, world ENU, m. A height at or below the ground contact height starts on the ground.
    pub position_enu: [f64; 3],
    /// Heading, rad (ENU: 0 faces east, positive counter-clockwise). Roll and pitch start at zero.
    pub yaw_rad: f64,
    /// Velocity, world ENU, m/s.
    pub velocity_enu: [f64; 3],
    /// Rotor speeds at reset.
    pub rotors: RotorStart,
}

impl Default for InitialState {
    fn default() -> Self {
        Self {
            position_enu: [0.0, 0.0, 3.0],
            yaw_rad: 0.0,
            velocity_enu: [0.0; 3],
            rotors: RotorStart::Hover,
        }
    }
}

/// What the simulation is told to do for one or more controller ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Roll, pitch, yaw rate, thrust through the RotorS low-level controller.
    Attitude(AttitudeCommand),
    /// Rotor speed commands (rad/s) straight to the motors; entries past the rotor count are ignored.
    RotorSpeeds([f64; MAX_ROTORS]),
}

impl Command {
    /// All motors commanded to stop.
    pub const STOP: Command = Command::RotorSpeeds([0.0; MAX_ROTORS]);

    fn validate(&self, n: usize) -> Result<(), SimError> {
        let check = |field, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(SimError::NonFiniteCommand { field, value })
            }
        };
        match self {
            Command::Attitude(c) => {
                check("roll_rad", c.roll_rad)?;
                check("pitch_rad", c.pitch_rad)?;
                check("yaw_rate_rad_s", c.yaw_rate_rad_s)?;
                check("thrust_n", c.thrust_n)
            }
            Command::RotorSpeeds(w) => w[..n].iter().try_for_each(|&v| check("rotor_speed", v)),
        }
    }
}

/// A touchdown on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    /// When, s.
    pub time_s: f64,
    /// Downward speed at impact, m/s.
    pub vertical_speed_m_s: f64,
    /// Angle between body z and world z at impact, rad.
    pub tilt_rad: f64,
    /// Whether it was hard enough (fast or tilted) to count as a crash.
    pub crash: bool,
}

/// Events during one stepping call.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepReport {
    /// The last touchdown (crash or not), if any.
    pub touchdown: Option<Touchdown>,
    /// The first crash, if any.
    pub crash: Option<Touchdown>,
    /// Whether the vehicle left the ground.
    pub liftoff: bool,
}

/// The observable vehicle state. Frames and units are in the names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Sim time since reset, s.
    pub time_s: f64,
    /// Body origin (the centre of mass), world ENU, m.
    pub position_enu: Vector3<f64>,
    /// Velocity, world ENU, m/s.
    pub velocity_enu: Vector3<f64>,
    /// Attitude: the rotation taking body FLU coordinates to world ENU coordinates (unit norm).
    pub attitude: UnitQuaternion<f64>,
    /// Angular velocity, body FLU, rad/s.
    pub omega_flu: Vector3<f64>,
    /// Rotor speeds, rad/s (first `n_rotors` entries).
    pub rotor_speed_rad_s: [f64; MAX_ROTORS],
    /// Rotor speed commands now applied, rad/s (after the max-speed clamp): the controller's (or the
    /// caller's) commands; a motor with an efficiency below 1 (a fault) lags towards less.
    pub rotor_command_rad_s: [f64; MAX_ROTORS],
    /// Number of rotors.
    pub n_rotors: usize,
    /// Wind velocity at the body origin, world ENU, m/s.
    pub wind_velocity_enu: Vector3<f64>,
    /// Wind force on the body (constant force and gusts), world ENU, N.
    pub wind_force_enu: Vector3<f64>,
    /// Whether the vehicle rests on the ground.
    pub on_ground: bool,
    /// Whether a crash has happened since reset (latched).
    pub crashed: bool,
}

impl VehicleState {
    /// Roll, pitch, yaw in ENU/FLU (Z-Y-X), rad.
    pub fn euler_rpy(&self) -> [f64; 3] {
        crate::frames::euler_rpy(&self.attitude)
    }

    /// Rotor speeds, rad/s.
    pub fn rotor_speeds(&self) -> &[f64] {
        &self.rotor_speed_rad_s[..self.n_rotors]
    }
}

/// Rigid-body state as the integrator sees it (the quaternion is renormalised between steps only).
#[derive(Clone, Copy)]
struct Body {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
}

impl Body {
    fn add(&self, d: &Body, h: f64) -> Body {
        Body {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            q: self.q + d.q * h,
            w: self.w + d.w * h,
        }
    }
}

/// One simulated vehicle: a shared model plus its own state.
#[derive(Debug, Clone)]
pub struct Sim {
    model: Arc<SimModel>,
    state: VehicleState,
    gusts: Option<GustState>,
    turbulence: Option<DrydenState>,
    steps: u64,
    seed: u64,
    /// Each motor's efficiency (thrust fraction, 1 nominal) and the factor on its rotor speed
    /// command, sqrt(efficiency).
    efficiency: [f64; MAX_ROTORS],
    speed_factor: [f64; MAX_ROTORS],
    /// The episode's scheduled fault, and whether it has set in.
    fault: Option<ScheduledFault>,
    fault_applied: bool,
}

impl Sim {
    /// A simulation of `model` reset to `initial`, with `seed` for the random gusts.
    pub fn new(model: Arc<SimModel>, initial: &InitialState, seed: u64) -> Result<Self, SimError> {
        let n = model.n;
        let mut sim = Sim {
            state: VehicleState {
                time_s: 0.0,
                position_enu: Vector3::zeros(),
                velocity_enu: Vector3::zeros(),
                attitude: UnitQuaternion::identity(),
                omega_flu: Vector3::zeros(),
                rotor_speed_rad_s: [0.0; MAX_ROTORS],
                rotor_command_rad_s: [0.0; MAX_ROTORS],
                n_rotors: n,
                wind_velocity_enu: Vector3::zeros(),
                wind_force_enu: Vector3::zeros(),
                on_ground: false,
                crashed: false,
            },
            model,
            gusts: None,
            turbulence: None,
            steps: 0,
            seed,
            efficiency: [1.0; MAX_ROTORS],
            speed_factor: [1.0; MAX_ROTORS],
            fault: None,
            fault_applied: false,
        };
        sim.reset(initial, seed)?;
        Ok(sim)
    }

    /// Restarts the episode at `initial` with time 0 and a new gust seed. Every motor is nominal
    /// again, and the episode's scheduled fault (`faults`) is drawn with `seed`.
    pub fn reset(&mut self, initial: &InitialState, seed: u64) -> Result<(), SimError> {
        let bad = |field| SimError::NonFiniteInitialState { field };
        if !initial.position_enu.iter().all(|v| v.is_finite()) {
            return Err(bad("position_enu"));
        }
        if !initial.velocity_enu.iter().all(|v| v.is_finite()) {
            return Err(bad("velocity_enu"));
        }
        if !initial.yaw_rad.is_finite() {
            return Err(bad("yaw_rad"));
        }
        let m = &*self.model;
        let cfg = &m.config;
        let mut p = Vector3::from(initial.position_enu);
        let ground = &cfg.ground;
        let on_ground = ground.enabled && p.z <= ground.contact_height_m + 1e-9;
        if on_ground {
            p.z = ground.contact_height_m;
        }
        let w0 = match initial.rotors {
            RotorStart::Hover => cfg.airframe.hover_rotor_speed(cfg.gravity_m_s2),
            RotorStart::Stopped => 0.0,
        };
        let mut speeds = [0.0; MAX_ROTORS];
        speeds[..m.n].fill(w0);
        let s = &mut self.state;
        s.time_s = 0.0;
        s.position_enu = p;
        s.velocity_enu = if on_ground {
            Vector3::zeros()
        } else {
            Vector3::from(initial.velocity_enu)
        };
        s.attitude = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), initial.yaw_rad);
        s.omega_flu = Vector3::zeros();
        s.rotor_speed_rad_s = speeds;
        s.rotor_command_rad_s = speeds;
        s.on_ground = on_ground;
        s.crashed = false;
        self.steps = 0;
        self.seed = seed;
        self.gusts = m.wind.gust_state(seed, 0.0);
        self.turbulence = m.wind.turbulence_state(seed, m.dt);
        self.efficiency = [1.0; MAX_ROTORS];
        self.speed_factor = [1.0; MAX_ROTORS];
        self.fault = cfg.faults.schedule(seed);
        self.fault_applied = false;
        self.refresh_wind();
        Ok(())
    }

    /// Each motor's efficiency: the fraction of its nominal thrust it delivers (1 nominal, 0 off).
    pub fn motor_efficiency(&self) -> &[f64] {
        &self.efficiency[..self.model.n]
    }

    /// Sets motor `rotor`'s (counted from 0) efficiency, a thrust fraction in [0, 1] (1 restores
    /// it): from the next physics step its rotor lags towards sqrt(efficiency) x its command. The
    /// low-level controller is not told. A bad index or value is refused and nothing changes.
    pub fn set_motor_efficiency(&mut self, rotor: usize, efficiency: f64) -> Result<(), SimError> {
        let rotors = self.model.n;
        if rotor >= rotors {
            return Err(SimError::Motor { rotor, rotors });
        }
        let e = valid_efficiency(efficiency).map_err(SimError::Efficiency)?;
        self.efficiency[rotor] = e;
        self.speed_factor[rotor] = e.sqrt();
        Ok(())
    }

    /// The current episode's scheduled fault (`faults` in the config), if any.
    pub fn scheduled_fault(&self) -> Option<ScheduledFault> {
        self.fault
    }

    /// The model.
    pub fn model(&self) -> &Arc<SimModel> {
        &self.model
    }

    /// The current state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The random gust now running or next to come, if random gusts are on.
    pub fn current_random_gust(&self) -> Option<&crate::wind::Gust> {
        self.gusts.as_ref().map(|g| g.current())
    }

    /// The command that holds a level hover in calm air.
    pub fn hover_command(&self) -> AttitudeCommand {
        self.model.hover_command()
    }

    /// Advances one controller tick (`1 / controller.rate_hz`, 0.01 s by default).
    pub fn step_tick(&mut self, cmd: &Command) -> Result<StepReport, SimError> {
        self.step_ticks(cmd, 1)
    }

    /// Advances `duration_s`, which must be a whole number of controller ticks (0.05 s: 5 ticks).
    pub fn step_for(&mut self, cmd: &Command, duration_s: f64) -> Result<StepReport, SimError> {
        let period = self.model.period;
        let ratio = duration_s / period;
        let ticks = ratio.round();
        if !(ticks >= 1.0 && (ratio - ticks).abs() <= 1e-6 * ticks) {
            return Err(SimError::Duration {
                duration_s,
                period_s: period,
            });
        }
        self.step_ticks(cmd, ticks as u32)
    }

    /// Advances `ticks` controller ticks with `cmd` held. A non-finite command is refused and nothing moves.
    pub fn step_ticks(&mut self, cmd: &Command, ticks: u32) -> Result<StepReport, SimError> {
        let model = Arc::clone(&self.model);
        let m = &*model;
        cmd.validate(m.n)?;
        let max = m.config.airframe.max_rot_velocity_rad_s;
        let mut report = StepReport::default();
        for _ in 0..ticks {
            let mut w_cmd = match cmd {
                Command::Attitude(c) => {
                    m.controller
                        .rotor_speeds(&self.state.attitude, &self.state.omega_flu, c)
                }
                Command::RotorSpeeds(w) => *w,
            };
            for w in w_cmd[..m.n].iter_mut() {
                *w = w.clamp(0.0, max);
            }
            self.state.rotor_command_rad_s = w_cmd;
            for _ in 0..m.substeps {
                self.physics_step(m, &mut report);
            }
        }
        self.refresh_wind();
        Ok(report)
    }

    /// The wind velocity at the vehicle now: the mean wind plus the turbulence.
    fn wind_velocity(&self, m: &SimModel) -> Vector3<f64> {
        let mean = m.wind.velocity_at(&self.state.position_enu);
        match &self.turbulence {
            Some(t) => mean + t.velocity_enu(),
            None => mean,
        }
    }

    fn refresh_wind(&mut self) {
        let m = &*self.model;
        self.state.wind_velocity_enu = self.wind_velocity(m);
        self.state.wind_force_enu = m.wind.force_at(self.state.time_s, self.gusts.as_mut());
    }

    /// Rotor speeds at the stage offsets 0, dt/2 and dt: the exact solution of the first-order lag
    /// towards the held command (the value at dt equals RotorS's discrete filter).
    /// A motor of efficiency e lags towards sqrt(e) x its command (`c * 1.0` is `c`: nominal
    /// motors are bit for bit the model without faults).
    fn rotor_profiles(&self, m: &SimModel) -> [[f64; MAX_ROTORS]; 3] {
        let mut out = [[0.0; MAX_ROTORS]; 3];
        let speeds = self.state.rotor_speed_rad_s.iter();
        let commands = self.state.rotor_command_rad_s.iter();
        let factors = self.speed_factor.iter();
        for (i, ((&w0, &c), &k)) in speeds.zip(commands).zip(factors).enumerate().take(m.n) {
            let c = c * k;
            let d = if c > w0 { &m.decay_up } else { &m.decay_down };
            out[0][i] = w0;
            out[1][i] = c + (w0 - c) * d[0];
            out[2][i] = c + (w0 - c) * d[1];
        }
        out
    }

    fn physics_step(&mut self, m: &SimModel, report: &mut StepReport) {
        let cfg = &m.config;
        let dt = m.dt;
        let t = self.state.time_s;
        if let Some(f) = self.fault
            && !self.fault_applied
            && t >= f.time_s
        {
            self.fault_applied = true;
            self.efficiency[f.rotor] = f.efficiency;
            self.speed_factor[f.rotor] = f.efficiency.sqrt();
        }
        let wind_v = self.wind_velocity(m);
        if let Some(turbulence) = &mut self.turbulence {
            turbulence.advance();
        }
        let f_ext = m.wind.force_at(t, self.gusts.as_mut());
        let speeds = self.rotor_profiles(m);
        let y0 = Body {
            p: self.state.position_enu,
            v: self.state.velocity_enu,
            q: *self.state.attitude.quaternion(),
            w: self.state.omega_flu,
        };
        let mut resting = false;
        if self.state.on_ground {
            let d = derivative(m, &y0, &speeds[0], &wind_v, &f_ext);
            if d.v.z <= 0.0 {
                resting = true;
            } else {
                self.state.on_ground = false;
                report.liftoff = true;
            }
        }
        if !resting {
            let k1 = derivative(m, &y0, &speeds[0], &wind_v, &f_ext);
            let k2 = derivative(m, &y0.add(&k1, 0.5 * dt), &speeds[1], &wind_v, &f_ext);
            let k3 = derivative(m, &y0.add(&k2, 0.5 * dt), &speeds[1], &wind_v, &f_ext);
            let k4 = derivative(m, &y0.add(&k3, dt), &speeds[2], &wind_v, &f_ext);
            let s = &mut self.state;
            let h = dt / 6.0;
            s.position_enu = y0.p + (k1.p + 2.0 * k2.p + 2.0 * k3.p + k4.p) * h;
            s.velocity_enu = y0.v + (k1.v + 2.0 * k2.v + 2.0 * k3.v + k4.v) * h;
            s.attitude =
                UnitQuaternion::new_normalize(y0.q + (k1.q + k2.q * 2.0 + k3.q * 2.0 + k4.q) * h);
            s.omega_flu = y0.w + (k1.w + 2.0 * k2.w + 2.0 * k3.w + k4.w) * h;
        }
        self.state.rotor_speed_rad_s = speeds[2];
        self.steps += 1;
        self.state.time_s = self.steps as f64 * dt;

        let ground = &cfg.ground;
        let s = &mut self.state;
        if ground.enabled && !s.on_ground && s.position_enu.z < ground.contact_height_m {
            let body_z = s.attitude * Vector3::z();
            let tilt_cos = body_z.z.clamp(-1.0, 1.0);
            let vertical_speed = -s.velocity_enu.z;
            let crash = vertical_speed > ground.crash_speed_m_s || tilt_cos < m.crash_tilt_cos;
            let td = Touchdown {
                time_s: s.time_s,
                vertical_speed_m_s: vertical_speed,
                tilt_rad: tilt_cos.acos(),
                crash,
            };
            // The landing gear stops the vehicle and levels it, keeping its heading.
            let r = s.attitude.to_rotation_matrix();
            let yaw = r[(1, 0)].atan2(r[(0, 0)]);
            s.position_enu.z = ground.contact_height_m;
            s.velocity_enu = Vector3::zeros();
            s.omega_flu = Vector3::zeros();
            s.attitude = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            s.on_ground = true;
            report.touchdown = Some(td);
            if crash {
                s.crashed = true;
                if report.crash.is_none() {
                    report.crash = Some(td);
                }
            }
        }
    }
}

/// Time derivative of the rigid body under rotor thrust, rotor drag and rolling moment against the
/// wind, yaw torques, wind forces, optional body drag and gravity.
#[inline]
fn derivative(
    m: &SimModel,
    y: &Body,
    speeds: &[f64; MAX_ROTORS],
    wind_v: &Vector3<f64>,
    f_ext: &Vector3<f64>,
) -> Body {
    let af = &m.config.airframe;
    let q = UnitQuaternion::new_normalize(y.q);
    let r: Matrix3<f64> = *q.to_rotation_matrix().matrix();
    let rt = r.transpose();
    let air_rel_enu = y.v - wind_v;
    // Air-relative velocity of the body origin in body axes; a rotor point adds omega x r. The rotor
    // axis is body z, so the part perpendicular to it is the body x-y part.
    let u = rt * air_rel_enu;
    let mut force = Vector3::zeros();
    let mut torque = Vector3::zeros();
    let rotors = m.rotor_pos.iter().zip(&m.spin).zip(speeds);
    for ((ri, spin), &wi) in rotors.take(m.n) {
        let vi = u + y.w.cross(ri);
        let thrust = af.motor_constant * wi * wi;
        let aw = wi.abs();
        let drag = -aw * af.rotor_drag_coefficient;
        let fi = Vector3::new(drag * vi.x, drag * vi.y, thrust);
        force += fi;
        torque += ri.cross(&fi);
        let roll = -aw * af.rolling_moment_coefficient;
        torque.x += roll * vi.x;
        torque.y += roll * vi.y;
        torque.z -= spin * af.moment_constant_m * thrust;
    }
    let f_ext_body = rt * f_ext;
    torque += m.wind.force_offset_flu().cross(&f_ext_body);
    let mass = af.mass_kg;
    let mut f_world = r * force + f_ext - air_rel_enu * af.body_drag_coefficient;
    f_world.z -= mass * m.config.gravity_m_s2;
    let jw = m.inertia.component_mul(&y.w);
    let w_dot = (torque - y.w.cross(&jw)).component_div(&m.inertia);
    let q_dot = q.quaternion() * Quaternion::from_parts(0.0, y.w) * 0.5;
    Body {
        p: y.v,
        v: f_world / mass,
        q: q_dot,
        w: w_dot,
    }
}
