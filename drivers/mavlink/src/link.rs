//! A MAVLink 2 link as MAVLink users know it: a connection string (`udpin:HOST:PORT`,
//! `udpout:HOST:PORT`, `tcpin:HOST:PORT`, `tcpout:HOST:PORT`, `serial:PATH:BAUD`), our own
//! system and component ids, per-link sequence numbers (kept by the `mavlink` crate's
//! connection, one counter per link in write order) and optional message signing with a
//! 32-byte secret key. A [`WireTap`] on the link sees every packet sent and received.
//!
//! A COMMAND_LONG or COMMAND_INT whose command id the dialect does not know cannot be
//! decoded by the `mavlink` crate (its `MavCmd` has no room for it): the link hands it over
//! as an [`UnknownCommand`] so that it can be answered, and [`Link::refuse_unknown`] sends
//! that COMMAND_ACK, built by hand (signed like the rest; its sequence number is the link's
//! own count, not the connection's, so a ground station may count one packet lost).

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::time::{Duration, SystemTime};

use mavlink::dialects::common::{COMMAND_ACK_DATA, MavCmd, MavMessage, MavResult};
use mavlink::error::{MessageReadError, ParserError};
use mavlink::{
    Connectable, ConnectionAddress, MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavConnection,
    MavHeader, MavlinkVersion, Message, MessageData, SigningConfig, SigningData,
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
    /// Signs what we build by hand (the connection's own signing state is not reachable).
    signing: Option<Arc<SigningData>>,
    /// Sequence numbers of what we build by hand.
    own_sequence: Arc<AtomicU8>,
}

/// What the link received (returned once per message and matched at once: not boxed, so a
/// receive allocates nothing).
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Received {
    /// A message of the dialect.
    Message(MavHeader, MavMessage),
    /// A command the dialect does not know.
    UnknownCommand(UnknownCommand),
}

/// A COMMAND_LONG or COMMAND_INT with a command id the dialect does not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownCommand {
    /// Who sent it.
    pub header: MavHeader,
    /// Its command id.
    pub command: u16,
    /// Its target system.
    pub target_system: u8,
    /// Its target component.
    pub target_component: u8,
}

const COMMAND_INT: u32 = 75;
const COMMAND_LONG: u32 = 76;

impl UnknownCommand {
    /// `raw` as an unknown command, if it is one: a COMMAND_LONG or COMMAND_INT (both carry
    /// the command at payload offset 28, the targets at 30 and 31) whose command id is not
    /// the dialect's.
    fn of(raw: &MAVLinkMessageRaw, error: &ParserError) -> Option<UnknownCommand> {
        let is_command = matches!(raw.message_id(), COMMAND_INT | COMMAND_LONG);
        if !is_command || !matches!(error, ParserError::InvalidEnum { enum_type: "MavCmd", .. }) {
            return None;
        }
        // MAVLink 2 drops trailing zero bytes of a payload.
        let mut payload = [0u8; 35];
        let n = raw.payload().len().min(payload.len());
        payload[..n].copy_from_slice(&raw.payload()[..n]);
        Some(UnknownCommand {
            header: header_of(raw),
            command: u16::from_le_bytes([payload[28], payload[29]]),
            target_system: payload[30],
            target_component: payload[31],
        })
    }
}

fn raw_bytes(raw: &MAVLinkMessageRaw) -> &[u8] {
    match raw {
        MAVLinkMessageRaw::V1(m) => m.raw_bytes(),
        MAVLinkMessageRaw::V2(m) => m.raw_bytes(),
    }
}

fn header_of(raw: &MAVLinkMessageRaw) -> MavHeader {
    MavHeader {
        system_id: raw.system_id(),
        component_id: raw.component_id(),
        sequence: raw.sequence(),
    }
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
        let config = |s: &Signing| SigningConfig::new(s.key, s.link_id, true, s.allow_unsigned);
        if let Some(s) = &settings.signing {
            connection.setup_signing(Some(config(s)));
        }
        let signing =
            settings.signing.as_ref().map(|s| Arc::new(SigningData::from_config(config(s))));
        Ok(Link {
            serial: settings.address.starts_with("serial:"),
            connection: Arc::new(connection),
            header: MavHeader {
                system_id: u32::from(settings.system_id),
                component_id: settings.component_id,
                sequence: 0,
            },
            tap: WireTap::off(),
            signing,
            own_sequence: Arc::new(AtomicU8::new(0)),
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
    /// retries its timeouts forever; its `try_recv` there is one read with the timeout, and
    /// decodes as it reads: an unknown command on a serial link is an undecodable message.)
    pub fn receive(&self) -> Result<Received, MessageReadError> {
        if self.serial {
            let (header, msg) = self.connection.try_recv()?;
            self.record(false, &header, &msg);
            return Ok(Received::Message(header, msg));
        }
        let raw = self.connection.recv_raw()?;
        match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
            Ok(msg) => {
                let header = header_of(&raw);
                self.record(false, &header, &msg);
                Ok(Received::Message(header, msg))
            }
            Err(e) => match UnknownCommand::of(&raw, &e) {
                Some(unknown) => {
                    self.record_bytes(false, raw_bytes(&raw));
                    Ok(Received::UnknownCommand(unknown))
                }
                None => Err(MessageReadError::Parse(e)),
            },
        }
    }

    /// Answers `unknown` with a COMMAND_ACK of `result` (UNSUPPORTED, normally) carrying its
    /// command id.
    pub fn refuse_unknown(
        &self,
        unknown: &UnknownCommand,
        result: MavResult,
    ) -> Result<bool, mavlink::error::MessageWriteError> {
        let ack = COMMAND_ACK_DATA {
            // A placeholder the dialect can encode; its two bytes are the id's below.
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            result,
            target_system: unknown.header.system_id as u8,
            target_component: unknown.header.component_id,
            ..COMMAND_ACK_DATA::DEFAULT
        };
        let header = MavHeader {
            sequence: self.own_sequence.fetch_add(1, Ordering::Relaxed),
            ..self.header
        };
        let mut raw = MAVLinkV2MessageRaw::new();
        if self.signing.is_some() {
            raw.serialize_message_for_signing(header, &MavMessage::COMMAND_ACK(ack));
        } else {
            raw.serialize_message(header, &MavMessage::COMMAND_ACK(ack));
        }
        // COMMAND_ACK's payload starts with the command (u16): put the id there and sum the
        // frame again (CRC over header and payload, with the message's CRC extra).
        let frame = raw.as_mut_slice();
        frame[10..12].copy_from_slice(&unknown.command.to_le_bytes());
        let end = 10 + usize::from(frame[1]);
        let crc = mavlink::calculate_crc(&frame[1..end], COMMAND_ACK_DATA::EXTRA_CRC);
        frame[end..end + 2].copy_from_slice(&crc.to_le_bytes());
        if let Some(signing) = &self.signing {
            signing.sign_message(&mut raw);
        }
        let raw = MAVLinkMessageRaw::V2(raw);
        let sent = self.connection.send_raw(&raw).map(|n| n > 0)?;
        if sent {
            self.record_bytes(true, raw_bytes(&raw));
        }
        Ok(sent)
    }

    /// To the tap, re-encoded unsigned (a sent packet's sequence number, which the
    /// connection assigns on writing, is not known here and reads 0).
    fn record(&self, sent: bool, header: &MavHeader, msg: &MavMessage) {
        if !self.tap.is_on() {
            return;
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(*header, msg);
        self.record_bytes(sent, raw.raw_bytes());
    }

    fn record_bytes(&self, sent: bool, bytes: &[u8]) {
        if !self.tap.is_on() {
            return;
        }
        let mut packet = [0; MAX_MAVLINK_PACKET];
        let len = bytes.len().min(MAX_MAVLINK_PACKET);
        packet[..len].copy_from_slice(&bytes[..len]);
        let frame = WireFrame::Mavlink { sent, len: len as u16, packet };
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
