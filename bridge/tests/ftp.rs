//! MAVLink FTP through the autopilot's message dispatch (no sockets): addressing, the reply's target,
//! the NAK without a served directory, AUTOPILOT_VERSION's FTP capability, and a path escape that
//! changes nothing.

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, Dest, LinkId, Out};
use gustpilot_bridge::codec::Incoming;
use gustpilot_bridge::ftp::{FtpError, FtpServer, Payload, Sandbox, op};
use gustpilot_sim::SimConfig;
use mavlink::MavHeader;
use mavlink::dialects::common::*;

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn autopilot() -> Autopilot {
    Autopilot::new(&AutopilotConfig::default(), SimConfig::default()).expect("autopilot")
}

fn request(seq: u16, opcode: u8, data: &[u8]) -> Payload {
    let mut p = Payload::default();
    p.set_seq(seq);
    p.set_opcode(opcode);
    p.set_data(data);
    p
}

/// The FTP replies to `p` sent to (target_system, target_component) on the offboard link.
fn send(
    ap: &mut Autopilot,
    target: (u8, u8),
    p: &Payload,
) -> Vec<(Dest, FILE_TRANSFER_PROTOCOL_DATA)> {
    let msg = MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: target.0,
        target_component: target.1,
        payload: p.0,
    });
    let mut out: Vec<Out> = Vec::new();
    ap.handle(LinkId::Offboard, Incoming::Message(GCS, msg), &mut out);
    out.into_iter()
        .filter_map(|o| match o.msg {
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => Some((o.to, f)),
            _ => None,
        })
        .collect()
}

#[test]
fn without_a_served_directory_every_request_is_file_not_found() {
    let mut ap = autopilot();
    let r = send(&mut ap, (1, 1), &request(7, op::LIST_DIRECTORY, b"/"));
    assert_eq!(r.len(), 1);
    let p = Payload(r[0].1.payload);
    assert_eq!(
        (p.seq(), p.opcode(), p.req_opcode()),
        (8, op::NAK, op::LIST_DIRECTORY)
    );
    assert_eq!(p.data(), [FtpError::FileNotFound as u8]);
}

#[test]
fn requests_for_the_vehicle_are_answered_to_their_sender_others_ignored() {
    let dir = std::env::temp_dir().join(format!("gustpilot-ftp-dispatch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("a.txt"), b"abc").unwrap();
    let mut ap = autopilot();
    ap.serve_ftp(FtpServer::new(Sandbox::new(&dir).unwrap()));
    // Another system, another component: no reply.
    assert!(send(&mut ap, (2, 1), &request(1, op::OPEN_FILE_RO, b"a.txt")).is_empty());
    assert!(send(&mut ap, (1, 50), &request(1, op::OPEN_FILE_RO, b"a.txt")).is_empty());
    // Broadcast and the autopilot: answered, on the link it came from, to the sender.
    for target in [(0, 0), (1, 1)] {
        let r = send(&mut ap, target, &request(3, op::CALC_FILE_CRC32, b"/a.txt"));
        assert_eq!(r.len(), 1, "{target:?}");
        assert_eq!(r[0].0, Dest::Reply(LinkId::Offboard));
        assert_eq!((r[0].1.target_system, r[0].1.target_component), (255, 190));
        assert_eq!(Payload(r[0].1.payload).opcode(), op::ACK);
    }
    let r = send(
        &mut ap,
        (1, 1),
        &request(9, op::CREATE_FILE, b"../gustpilot-x"),
    );
    assert_eq!(
        Payload(r[0].1.payload).data(),
        [FtpError::FileProtected as u8]
    );
    assert!(!dir.parent().unwrap().join("gustpilot-x").exists());
    let Some(MavMessage::AUTOPILOT_VERSION(v)) = ap.message(148) else {
        panic!("no AUTOPILOT_VERSION");
    };
    assert!(
        v.capabilities
            .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_FTP)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
