//! A fake Crazyflie firmware behind `crazyflie-link`'s public `ConnectionTrait`: it answers
//! what `Crazyflie::connect_from_link` asks during the connect handshake and records every
//! uplink packet. The bytes `crazyflie-lib`'s own commander and localization send must be
//! exactly the bytes this crate's `packets` module builds (which the bridge uses for what
//! `crazyflie-lib` cannot do: the packed-pose broadcast).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crazyflie_lib::{Crazyflie, NoTocCache};
use crazyflie_link::{Connection, ConnectionStatus, ConnectionTrait, Packet, RadioLinkStatistics};
use skein_crazyflie::packets;

const PLATFORM_PORT: u8 = 13;
/// The CRTP protocol version the fake reports (velocity setpoints need 12 or later).
const PROTOCOL_VERSION: u8 = 12;

struct FakeFirmware {
    uplink: Arc<Mutex<Vec<Packet>>>,
    down_tx: tokio::sync::mpsc::UnboundedSender<Packet>,
    down_rx: tokio::sync::Mutex<tokio::sync::mpsc::UnboundedReceiver<Packet>>,
}

impl FakeFirmware {
    fn new() -> (FakeFirmware, Arc<Mutex<Vec<Packet>>>) {
        let (down_tx, down_rx) = tokio::sync::mpsc::unbounded_channel();
        let uplink = Arc::new(Mutex::new(Vec::new()));
        (
            FakeFirmware {
                uplink: uplink.clone(),
                down_tx,
                down_rx: tokio::sync::Mutex::new(down_rx),
            },
            uplink,
        )
    }

    /// The firmware's answer to an uplink packet, if it has one. The handshake's requests
    /// (log and param TOC info, log reset, memory count) are all answered on the request's
    /// port and channel with the request's command byte first; zeros after it mean an empty
    /// TOC with CRC 0, a successful reset and no memories. The platform's protocol-version
    /// request is answered with a version.
    fn answer(pk: &Packet) -> Option<Packet> {
        let d = pk.get_data();
        let (port, ch) = (pk.get_port(), pk.get_channel());
        match port {
            PLATFORM_PORT if ch == 1 && d.first() == Some(&0) => {
                Some(Packet::new(port, ch, vec![0, PROTOCOL_VERSION]))
            }
            // Log (5), param (2), memory (4): the TOC / control / info channels.
            2 | 4 | 5 if ch <= 1 && !d.is_empty() => {
                let mut r = vec![d[0]];
                r.resize(8, 0);
                Some(Packet::new(port, ch, r))
            }
            _ => None,
        }
    }
}

#[async_trait::async_trait]
impl ConnectionTrait for FakeFirmware {
    async fn wait_close(&self) -> String {
        String::new()
    }
    async fn close(&self) {}
    async fn status(&self) -> ConnectionStatus {
        ConnectionStatus::Connected
    }
    async fn wait_disconnect(&self) {
        std::future::pending::<()>().await
    }
    async fn send_packet(&self, packet: Packet) -> Result<(), crazyflie_link::Error> {
        if let Some(reply) = FakeFirmware::answer(&packet) {
            let _ = self.down_tx.send(reply);
        }
        self.uplink.lock().unwrap().push(packet);
        Ok(())
    }
    async fn recv_packet(&self) -> Result<Packet, crazyflie_link::Error> {
        match self.down_rx.lock().await.recv().await {
            Some(p) => Ok(p),
            None => std::future::pending().await,
        }
    }
    async fn link_statistics(&self) -> Option<RadioLinkStatistics> {
        None
    }
}

fn bytes(p: &Packet) -> Vec<u8> {
    p.clone().into()
}

/// Wait (with a deadline, never a fixed sleep) until the recorded uplink has `n` packets
/// on `port`.
async fn wait_for(rec: &Arc<Mutex<Vec<Packet>>>, port: u8, n: usize) -> Vec<Packet> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let got: Vec<Packet> = rec
            .lock()
            .unwrap()
            .iter()
            .filter(|p| p.get_port() == port)
            .cloned()
            .collect();
        if got.len() >= n {
            return got;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "only {} packets on port {port}",
            got.len()
        );
        tokio::task::yield_now().await;
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crazyflie_lib_connects_to_the_fake_and_sends_the_bytes_the_bridge_builds() {
    let (fake, rec) = FakeFirmware::new();
    let link = Connection::new(Box::new(fake));
    let cf = tokio::time::timeout(
        Duration::from_secs(10),
        Crazyflie::connect_from_link(link, NoTocCache),
    )
    .await
    .expect("handshake timed out")
    .expect("handshake failed");
    // The handshake asked for the protocol version first.
    let first = rec.lock().unwrap()[0].clone();
    assert_eq!(bytes(&first), vec![0xD1, 0x00]);

    cf.commander
        .setpoint_velocity_world(0.25, -0.5, 1.0, 0.0)
        .await
        .unwrap();
    cf.commander.notify_setpoint_stop(100).await.unwrap();
    let sent = wait_for(&rec, packets::GENERIC_SETPOINT_PORT, 2).await;
    assert_eq!(
        bytes(&sent[0]),
        bytes(&packets::velocity_world([0.25, -0.5, 1.0], 0.0))
    );
    assert_eq!(bytes(&sent[1]), bytes(&packets::notify_setpoint_stop(100)));

    // The single-vehicle external pose crazyflie-lib sends is unicast and 29 bytes of
    // floats; the bridge's packed broadcast carries two vehicles in 23 bytes.
    cf.localization
        .external_pose
        .send_external_pose([0.1, 0.2, 0.7], [0.0, 0.0, 0.0, 1.0])
        .await
        .unwrap();
    let loc = wait_for(&rec, packets::LOCALIZATION_PORT, 1).await;
    assert_eq!(loc[0].get_channel(), packets::LOCALIZATION_GENERIC_CHANNEL);
    assert_eq!(loc[0].get_data()[0], 8, "EXT_POSE");
    assert_eq!(loc[0].get_data().len(), 29);
    let (packed, _) = packets::packed_poses(&[
        packets::PackedPose {
            id: 1,
            pos_m: [0.1, 0.2, 0.7],
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        },
        packets::PackedPose {
            id: 2,
            pos_m: [0.6, 0.2, 0.7],
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        },
    ]);
    assert_eq!(packed.len(), 1);
    assert_eq!(packed[0].get_data().len(), 23);
    assert_eq!(
        packed[0].get_header(),
        loc[0].get_header(),
        "same port and channel"
    );

    // crazyflie-lib's e-stop is a unicast to the supervisor (port 9, channel 1); the
    // bridge's broadcast one goes to the localization service, which every vehicle on the
    // channel hears.
    cf.supervisor.send_emergency_stop().await.unwrap();
    let sup = wait_for(&rec, 9, 1).await;
    assert_eq!(bytes(&sup[0]), vec![0x91, 0x03]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bridge_command_goes_out_through_crazyflie_lib_as_exactly_its_packets() {
    use skein_crazyflie::core::Cmd;
    let (fake, rec) = FakeFirmware::new();
    let cf = tokio::time::timeout(
        Duration::from_secs(10),
        Crazyflie::connect_from_link(Connection::new(Box::new(fake)), NoTocCache),
    )
    .await
    .expect("handshake timed out")
    .expect("handshake failed");
    let handshake = rec.lock().unwrap().len();
    let cmds = [
        Cmd::TakeOff {
            height: 0.7,
            duration_s: 2.0,
        },
        Cmd::Velocity([0.125, -0.25, 0.05]),
        Cmd::HandOver {
            pos: [0.5, -1.0, 0.7],
            yaw: 1.25,
            duration_s: 0.5,
        },
        Cmd::Land { duration_s: 2.5 },
        Cmd::MotorsOff,
        Cmd::EmergencyStop,
    ];
    let mut want = Vec::new();
    for c in cmds {
        skein_crazyflie::node::send_cmd(&cf, c).await.unwrap();
        want.extend(c.packets().iter().map(bytes));
    }
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let got: Vec<Vec<u8>> = rec.lock().unwrap()[handshake..].iter().map(bytes).collect();
        if got.len() >= want.len() {
            assert_eq!(got, want);
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "only {} of {} packets",
            got.len(),
            want.len()
        );
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_udp_link_is_one_datagram_per_packet_in_crazysim_style() {
    use skein_crazyflie::link::{UdpLink, UDP_GOODBYE, UDP_HELLO};
    let peer = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let link = UdpLink::open(peer.local_addr().unwrap()).await.unwrap();
    let mut buf = [0u8; 64];
    let (n, from) = peer.recv_from(&mut buf).await.unwrap();
    assert_eq!(&buf[..n], &[UDP_HELLO], "hello first");
    link.send_packet(packets::velocity_world([0.25, -0.5, 1.0], 0.0))
        .await
        .unwrap();
    let (n, _) = peer.recv_from(&mut buf).await.unwrap();
    assert_eq!(
        buf[..n].to_vec(),
        bytes(&packets::velocity_world([0.25, -0.5, 1.0], 0.0))
    );
    // An empty datagram is no packet (it has no header); the next one is.
    peer.send_to(&[], from).await.unwrap();
    peer.send_to(&[0xD1, 0x00, 12], from).await.unwrap();
    let p = tokio::time::timeout(Duration::from_secs(5), link.recv_packet())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(
        (p.get_port(), p.get_channel(), p.get_data().clone()),
        (13, 1, vec![0, 12])
    );
    link.close().await;
    let (n, _) = peer.recv_from(&mut buf).await.unwrap();
    assert_eq!(&buf[..n], &[UDP_GOODBYE]);
    assert!(link.send_packet(packets::hl_stop()).await.is_err(), "closed");
    assert!(!link.wait_close().await.is_empty());
}
