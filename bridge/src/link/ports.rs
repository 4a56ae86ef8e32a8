//! PX4 SITL's port scheme, in one place: instance N of a vehicle listens on GCS 18570+N (sending to
//! 14550+N) and offboard 14580+N (sending to 14540+N). [`InstancePorts::for_instance`] computes them.
//!
//! The tools that start vehicles of their own draw instances from named [`InstancePool`]s. Since the
//! four base ports lie 10, 30, 40, 3990, 4020 and 4030 apart, instance N's remote GCS port 14550+N is
//! instance N+10's remote offboard port, and so on: the pools are chosen so that no port of one pool
//! is a port of another ([`InstancePool::ports`] and [`ports_clear_of`] refuse an instance that
//! would be), and each pool is at most 10 instances wide, so that its own instances do not collide
//! either. (Eval used 100.. and training over MAVLink 90..: 14550+90 = 14540+100.)

use std::net::{IpAddr, SocketAddr};
use std::ops::Range;

/// GCS link: the vehicle's local port for instance 0.
pub const GCS_LOCAL_BASE: u16 = 18570;
/// GCS link: where the vehicle sends first, instance 0 (QGroundControl, MAVProxy).
pub const GCS_REMOTE_BASE: u16 = 14550;
/// Offboard link: the vehicle's local port for instance 0.
pub const OFFBOARD_LOCAL_BASE: u16 = 14580;
/// Offboard link: where the vehicle sends first, instance 0 (MAVSDK, offboard controllers).
pub const OFFBOARD_REMOTE_BASE: u16 = 14540;

/// The largest pool width whose instances do not collide with each other (the smallest distance
/// between two base ports).
pub const MAX_POOL_WIDTH: u16 = 10;

/// Why an instance has no usable ports.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PortError {
    /// A base port plus the instance does not fit in a u16.
    #[error("instance {instance}: port {base} + {instance} is beyond 65535")]
    Overflow {
        /// The instance.
        instance: u16,
        /// The base port that overflowed.
        base: u16,
    },
    /// The instance is not one of the pool's.
    #[error("instance {instance} is outside the {pool} pool (instances {start}..{end})")]
    OutsidePool {
        /// The instance.
        instance: u16,
        /// The pool's name.
        pool: &'static str,
        /// The pool's first instance.
        start: u16,
        /// One past the pool's last instance.
        end: u16,
    },
    /// A port of the instance is a port of an instance of another pool.
    #[error(
        "instance {instance}: port {port} is also a port of instance {other_instance} of the {other_pool} pool (instances {other_start}..{other_end})"
    )]
    Collides {
        /// The instance.
        instance: u16,
        /// The shared port.
        port: u16,
        /// The other pool's name.
        other_pool: &'static str,
        /// The instance of the other pool that has the port.
        other_instance: u16,
        /// The other pool's first instance.
        other_start: u16,
        /// One past the other pool's last instance.
        other_end: u16,
    },
}

/// The four UDP ports of one PX4 SITL instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct InstancePorts {
    /// The instance.
    pub instance: u16,
    /// GCS link, local (18570+N).
    pub gcs_local: u16,
    /// GCS link, remote (14550+N).
    pub gcs_remote: u16,
    /// Offboard link, local (14580+N).
    pub offboard_local: u16,
    /// Offboard link, remote (14540+N).
    pub offboard_remote: u16,
}

impl InstancePorts {
    /// The ports of instance `n`, or [`PortError::Overflow`] where one would pass 65535.
    pub fn for_instance(n: u16) -> Result<Self, PortError> {
        let add = |base: u16| {
            base.checked_add(n)
                .ok_or(PortError::Overflow { instance: n, base })
        };
        Ok(Self {
            instance: n,
            gcs_local: add(GCS_LOCAL_BASE)?,
            gcs_remote: add(GCS_REMOTE_BASE)?,
            offboard_local: add(OFFBOARD_LOCAL_BASE)?,
            offboard_remote: add(OFFBOARD_REMOTE_BASE)?,
        })
    }

    /// All four ports: GCS local, GCS remote, offboard local, offboard remote.
    pub fn all(&self) -> [u16; 4] {
        [
            self.gcs_local,
            self.gcs_remote,
            self.offboard_local,
            self.offboard_remote,
        ]
    }

    /// The GCS link's (local, remote) addresses: local on `bind`, remote on `remote_ip`.
    pub fn gcs(&self, bind: IpAddr, remote_ip: IpAddr) -> (SocketAddr, SocketAddr) {
        (
            SocketAddr::new(bind, self.gcs_local),
            SocketAddr::new(remote_ip, self.gcs_remote),
        )
    }

    /// The offboard link's (local, remote) addresses: local on `bind`, remote on `remote_ip`.
    pub fn offboard(&self, bind: IpAddr, remote_ip: IpAddr) -> (SocketAddr, SocketAddr) {
        (
            SocketAddr::new(bind, self.offboard_local),
            SocketAddr::new(remote_ip, self.offboard_remote),
        )
    }
}

/// The instance pools of the tools that start vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InstancePool {
    /// `gustpilot sim` by hand, `fly`, `demo` (instance 5) and PX4 SITL's own instances: 0..10.
    Interactive,
    /// `gustpilot eval --over-mavlink`: one lockstep vehicle per worker, 100..110.
    Eval,
    /// `gustpilot train --over-mavlink`: 150..160 (it was 90, whose ports collided with eval's).
    Train,
    /// The Python package's `backend="mavlink"` envs that start their own vehicle: 200..210.
    Python,
}

/// [`InstancePool::Interactive`]'s instances.
pub const INTERACTIVE_INSTANCES: Range<u16> = 0..10;
/// [`InstancePool::Eval`]'s instances.
pub const EVAL_INSTANCES: Range<u16> = 100..110;
/// [`InstancePool::Train`]'s instances.
pub const TRAIN_INSTANCES: Range<u16> = 150..160;
/// [`InstancePool::Python`]'s instances.
pub const PYTHON_INSTANCES: Range<u16> = 200..210;

impl InstancePool {
    /// Every pool.
    pub const ALL: [InstancePool; 4] = [
        InstancePool::Interactive,
        InstancePool::Eval,
        InstancePool::Train,
        InstancePool::Python,
    ];

    /// The pool's instances.
    pub fn instances(self) -> Range<u16> {
        match self {
            InstancePool::Interactive => INTERACTIVE_INSTANCES,
            InstancePool::Eval => EVAL_INSTANCES,
            InstancePool::Train => TRAIN_INSTANCES,
            InstancePool::Python => PYTHON_INSTANCES,
        }
    }

    /// The pool's first instance (the one a tool with one vehicle uses).
    pub fn first(self) -> u16 {
        self.instances().start
    }

    /// The pool's name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            InstancePool::Interactive => "interactive",
            InstancePool::Eval => "eval",
            InstancePool::Train => "train",
            InstancePool::Python => "python",
        }
    }

    /// The ports of instance `n` of this pool: refused ([`PortError::OutsidePool`]) unless `n` is
    /// one of the pool's instances, and ([`PortError::Collides`]) if a port is another pool's.
    pub fn ports(self, n: u16) -> Result<InstancePorts, PortError> {
        let r = self.instances();
        if !r.contains(&n) {
            return Err(PortError::OutsidePool {
                instance: n,
                pool: self.name(),
                start: r.start,
                end: r.end,
            });
        }
        ports_clear_of(n, Some(self))
    }
}

/// The ports of instance `n`, refused ([`PortError::Collides`]) where one of them is a port of an
/// instance of a pool other than `own` (None: of any pool); e.g. `gustpilot sim --instance 90`
/// would share 14640 with eval's instance 100.
pub fn ports_clear_of(n: u16, own: Option<InstancePool>) -> Result<InstancePorts, PortError> {
    let ports = InstancePorts::for_instance(n)?;
    for pool in InstancePool::ALL {
        if Some(pool) == own {
            continue;
        }
        for other in pool.instances() {
            // A pool instance whose ports overflow has none to collide with.
            let Ok(theirs) = InstancePorts::for_instance(other) else {
                continue;
            };
            if let Some(port) = ports.all().into_iter().find(|p| theirs.all().contains(p)) {
                let r = pool.instances();
                return Err(PortError::Collides {
                    instance: n,
                    port,
                    other_pool: pool.name(),
                    other_instance: other,
                    other_start: r.start,
                    other_end: r.end,
                });
            }
        }
    }
    Ok(ports)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    fn port_set(pool: InstancePool) -> HashSet<u16> {
        pool.instances()
            .flat_map(|n| {
                InstancePorts::for_instance(n)
                    .expect("pool ports fit")
                    .all()
            })
            .collect()
    }

    #[test]
    fn the_px4_scheme() {
        let p = InstancePorts::for_instance(0).expect("instance 0");
        assert_eq!(p.all(), [18570, 14550, 14580, 14540]);
        let p = InstancePorts::for_instance(7).expect("instance 7");
        assert_eq!(p.all(), [18577, 14557, 14587, 14547]);
        let ip = IpAddr::from([127, 0, 0, 1]);
        assert_eq!(p.gcs(ip, ip).0.port(), 18577);
        assert_eq!(p.offboard(ip, ip).1.port(), 14547);
    }

    #[test]
    fn overflow_is_an_error() {
        // 18570 + 46966 = 65536.
        assert_eq!(
            InstancePorts::for_instance(46966),
            Err(PortError::Overflow {
                instance: 46966,
                base: GCS_LOCAL_BASE
            })
        );
        assert!(InstancePorts::for_instance(46965).is_ok());
        let msg = InstancePorts::for_instance(u16::MAX)
            .expect_err("overflows")
            .to_string();
        assert!(msg.contains("beyond 65535"), "{msg}");
    }

    #[test]
    fn no_two_pools_share_a_port() {
        for (i, a) in InstancePool::ALL.iter().enumerate() {
            for b in &InstancePool::ALL[i + 1..] {
                let common: Vec<_> = port_set(*a).intersection(&port_set(*b)).copied().collect();
                assert!(common.is_empty(), "{a:?} and {b:?} share {common:?}");
            }
        }
    }

    #[test]
    fn no_two_instances_of_a_pool_share_a_port() {
        for pool in InstancePool::ALL {
            let r = pool.instances();
            assert!(r.len() <= usize::from(MAX_POOL_WIDTH), "{pool:?}");
            // 4 distinct ports per instance, none shared: the set has them all.
            assert_eq!(port_set(pool).len(), 4 * r.len(), "{pool:?}");
        }
    }

    #[test]
    fn every_pool_instance_is_accepted_and_system_ids_fit() {
        for pool in InstancePool::ALL {
            for n in pool.instances() {
                assert_eq!(pool.ports(n).map(|p| p.instance), Ok(n));
                // PX4 SITL: MAV_SYS_ID = instance + 1, at most 250.
                assert!(n < 250, "{pool:?} {n}");
            }
        }
    }

    #[test]
    fn the_old_train_instance_collides_with_eval() {
        // Training over MAVLink used 90: its GCS remote 14640 is eval instance 100's offboard remote.
        let e = ports_clear_of(90, None).expect_err("collides");
        assert_eq!(
            e,
            PortError::Collides {
                instance: 90,
                port: 14640,
                other_pool: "eval",
                other_instance: 100,
                other_start: 100,
                other_end: 110,
            }
        );
        assert!(e.to_string().contains("eval pool"), "{e}");
        // And a pool instance beyond its pool is refused, even where its ports are free.
        assert!(matches!(
            InstancePool::Train.ports(90),
            Err(PortError::OutsidePool { pool: "train", .. })
        ));
        assert!(matches!(
            InstancePool::Eval.ports(110),
            Err(PortError::OutsidePool { .. })
        ));
        // An instance clear of every pool.
        assert!(ports_clear_of(300, None).is_ok());
        // A pool's own instances are not collisions with itself.
        assert!(ports_clear_of(100, Some(InstancePool::Eval)).is_ok());
        assert!(ports_clear_of(100, None).is_err());
    }
}
