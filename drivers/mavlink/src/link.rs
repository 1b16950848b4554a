//! A MAVLink 2 link as MAVLink users know it: a connection string (`udpin:HOST:PORT`,
//! `udpout:HOST:PORT`, `tcpin:HOST:PORT`, `tcpout:HOST:PORT`, `serial:PATH:BAUD`), our own
//! system and component ids, per-link sequence numbers (kept by the `mavlink` crate's
//! connection, one counter per link in write order) and optional message signing with a
//! 32-byte secret key. A [`WireTap`] on the link sees every packet sent and received.

use std::io;
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use mavlink::dialects::common::MavMessage;
use mavlink::{
    Connectable, ConnectionAddress, MAVLinkV2MessageRaw, MavConnection, MavHeader, MavlinkVersion,
};
use ugv_backend::{MAX_MAVLINK_PACKET, WireFrame, WireTap};

/// The connection type every link uses.
pub type Connection = mavlink::Connection<MavMessage>;

/// MAVLink 2 message signing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Signing {
    /// The shared secret.
    pub key: [u8; 32],
    /// Our link id in outgoing signatures.
    pub link_id: u8,
    /// Also accept unsigned messages (off: unsigned and badly signed ones are dropped).
    pub allow_unsigned: bool,
}

/// Parses a 64-digit hexadecimal secret key.
pub fn parse_key(hex: &str) -> Result<[u8; 32], String> {
    let hex = hex.trim();
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "a 32-byte key as 64 hexadecimal digits, got {} characters",
            hex.len()
        ));
    }
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        *k = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
    }
    Ok(key)
}

/// Where and who we are on a link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkSettings {
    /// Connection string, e.g. `udpout:127.0.0.1:14550`.
    pub address: String,
    /// Our system id.
    pub system_id: u8,
    /// Our component id.
    pub component_id: u8,
    /// Message signing, when configured.
    pub signing: Option<Signing>,
}

/// An open link: the connection and the header we send with.
#[derive(Clone)]
pub struct Link {
    /// The connection (shared by the link's threads; sends are serialised inside it).
    pub connection: Arc<Connection>,
    header: MavHeader,
    serial: bool,
    tap: WireTap,
}

/// Checks a connection string without opening it.
pub fn check_address(address: &str) -> io::Result<()> {
    let known = ["udpin", "udpout", "tcpin", "tcpout", "serial"];
    match address.split_once(':') {
        Some((scheme, _)) if known.contains(&scheme) => {
            ConnectionAddress::parse_address(address).map(|_| ())
        }
        _ => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{address:?}: expected udpin:, udpout:, tcpin:, tcpout: or serial:PATH:BAUD"),
        )),
    }
}

impl Link {
    /// Opens the link (`tcpin:` returns once a peer has connected). UDP and serial reads
    /// time out after `read_timeout` (TCP after the mavlink crate's 100 ms) so receive loops
    /// notice a stop.
    pub fn open(settings: &LinkSettings, read_timeout: Duration) -> io::Result<Link> {
        check_address(&settings.address)?;
        let address = match ConnectionAddress::parse_address(&settings.address)? {
            ConnectionAddress::Udp(c) => ConnectionAddress::Udp(c.read_timeout(read_timeout)),
            ConnectionAddress::Serial(c) => ConnectionAddress::Serial(c.timeout(read_timeout)),
            other => other,
        };
        let mut connection = address.connect::<MavMessage>()?;
        connection.set_protocol_version(MavlinkVersion::V2);
        connection.set_allow_recv_any_version(false);
        if let Some(s) = &settings.signing {
            connection.setup_signing(Some(mavlink::SigningConfig::new(
                s.key,
                s.link_id,
                true,
                s.allow_unsigned,
            )));
        }
        Ok(Link {
            serial: settings.address.starts_with("serial:"),
            connection: Arc::new(connection),
            header: MavHeader {
                system_id: u32::from(settings.system_id),
                component_id: settings.component_id,
                sequence: 0,
            },
            tap: WireTap::off(),
        })
    }

    /// The link with every packet it sends and receives recorded to `tap`.
    pub fn tapped(self, tap: WireTap) -> Link {
        Link { tap, ..self }
    }

    /// Sends one message with our ids (the connection numbers it); false when it could not
    /// go out yet (a `udpin:` link before its peer's first message). Errors are returned,
    /// not retried: every stream we send is periodic and the next message supersedes this.
    pub fn send(&self, msg: &MavMessage) -> Result<bool, mavlink::error::MessageWriteError> {
        let sent = self.connection.send(&self.header, msg).map(|n| n > 0)?;
        if sent {
            self.record(true, &self.header, msg);
        }
        Ok(sent)
    }

    /// The next message, or an error once the read timeout passes with none, so receive
    /// loops can check for a stop. (The mavlink crate's blocking `recv` on a serial port
    /// retries its timeouts forever; its `try_recv` there is one read with the timeout.)
    pub fn receive(&self) -> Result<(MavHeader, MavMessage), mavlink::error::MessageReadError> {
        let (header, msg) =
            if self.serial { self.connection.try_recv() } else { self.connection.recv() }?;
        self.record(false, &header, &msg);
        Ok((header, msg))
    }

    /// To the tap, re-encoded unsigned (a sent packet's sequence number, which the
    /// connection assigns on writing, is not known here and reads 0).
    fn record(&self, sent: bool, header: &MavHeader, msg: &MavMessage) {
        if !self.tap.is_on() {
            return;
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(*header, msg);
        let bytes = raw.raw_bytes();
        let mut packet = [0; MAX_MAVLINK_PACKET];
        packet[..bytes.len()].copy_from_slice(bytes);
        let frame = WireFrame::Mavlink { sent, len: bytes.len() as u16, packet };
        self.tap.record(SystemTime::now(), frame);
    }

    /// Our system id.
    pub fn system_id(&self) -> u8 {
        self.header.system_id as u8
    }

    /// Our component id.
    pub fn component_id(&self) -> u8 {
        self.header.component_id
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_64_hex_digits() {
        let key = parse_key(&"0f".repeat(32)).expect("valid");
        assert_eq!(key, [0x0f; 32]);
        assert!(parse_key("abc").unwrap_err().contains("64 hexadecimal"));
        assert!(parse_key(&"zz".repeat(32)).is_err());
    }

    #[test]
    fn connection_strings_are_checked() {
        for ok in ["udpin:0.0.0.0:14550", "udpout:127.0.0.1:14550", "tcpout:127.0.0.1:5760"] {
            check_address(ok).expect(ok);
        }
        for bad in ["udp:1.2.3.4:5", "127.0.0.1:14550", "serial:/dev/ttyUSB0", "file:/tmp/x"] {
            assert!(check_address(bad).is_err(), "{bad}");
        }
    }
}
