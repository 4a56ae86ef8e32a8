//! The link layer: MAVLink 2 on the wire and the two PX4 links. The codec (frames in and out, the
//! typed ENU setpoints decoded from the setpoint messages, the NED/FRD views of the state), message
//! signing, the simulated link faults, the PX4 port scheme, and the link/peer types every module
//! that talks ([`Out`], [`Dest`], [`LinkId`]) uses.
//!
//! No module above this one reads a MAVLink field of a setpoint or converts a frame: what comes up
//! is typed and in ENU/FLU; what goes down is converted here (through `gustpilot_sim::frames`).

use mavlink::dialects::common::MavMessage;

pub mod codec;
pub mod faults;
pub mod ports;
pub mod setpoint;
pub mod signing;

/// The two links, as PX4 SITL has them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkId {
    /// The ground-station link (QGroundControl, MAVProxy, pymavlink scripts).
    Gcs = 0,
    /// The offboard/API link (MAVSDK, offboard controllers), with the "onboard" stream rates.
    Offboard = 1,
}

/// Where an outgoing message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    /// Every link.
    All,
    /// One link (its remote address and every live peer).
    Link(LinkId),
    /// The sender of the message being handled, on its link (COMMAND_ACK and other direct answers);
    /// the whole link when there is no such sender.
    Reply(LinkId),
}

/// An outgoing message.
#[derive(Debug, Clone, PartialEq)]
pub struct Out {
    /// Where it goes.
    pub to: Dest,
    /// The message.
    pub msg: MavMessage,
}
