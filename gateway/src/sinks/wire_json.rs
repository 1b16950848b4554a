//! A back end's raw traffic ([`WireRecord`]) as the JSON of the recordings' `/can` and
//! `/mavlink` channels, with their JSON Schemas: a CAN frame as candump shows it (id, flags,
//! data bytes); a MAVLink packet with its header, its message decoded by the `mavlink`
//! crate's common dialect (field names as in the XML definitions) and the packet itself in
//! hex, for any MAVLink tool to decode again.

use mavlink::dialects::common::MavMessage;
use mavlink::{MavlinkVersion, Message};
use serde_json::{Value, json};
use ugv_backend::{WireFrame, WireRecord};

/// Which channel a record goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireChannel {
    /// `/can`.
    Can,
    /// `/mavlink`.
    Mavlink,
}

impl WireChannel {
    /// The channel's topic.
    pub fn topic(self) -> &'static str {
        match self {
            WireChannel::Can => "/can",
            WireChannel::Mavlink => "/mavlink",
        }
    }

    /// The schema's name.
    pub fn schema_name(self) -> &'static str {
        match self {
            WireChannel::Can => "ugv.CanFrame",
            WireChannel::Mavlink => "ugv.MavlinkPacket",
        }
    }

    /// The JSON Schema of the channel's messages.
    pub fn schema(self) -> String {
        let byte = json!({"type": "integer", "minimum": 0, "maximum": 255});
        let (required, properties) = match self {
            WireChannel::Can => (
                json!(["id", "extended", "remote", "dlc", "data"]),
                json!({
                    "id": {"type": "integer", "minimum": 0, "description": "the 11- or 29-bit identifier"},
                    "extended": {"type": "boolean", "description": "a 29-bit identifier"},
                    "remote": {"type": "boolean", "description": "a remote request"},
                    "dlc": {"type": "integer", "minimum": 0, "maximum": 8},
                    "data": {"type": "array", "items": byte, "maxItems": 8},
                }),
            ),
            WireChannel::Mavlink => (
                json!(["direction", "system_id", "component_id", "message_id", "packet"]),
                json!({
                    "direction": {"enum": ["sent", "received"]},
                    "system_id": byte,
                    "component_id": byte,
                    "sequence": {"type": ["integer", "null"], "description": "null for a sent packet (the connection numbers it on writing)"},
                    "message_id": {"type": "integer", "minimum": 0},
                    "name": {"type": ["string", "null"], "description": "the message's name; null if the common dialect does not know it"},
                    "message": {"type": ["object", "null"], "description": "the message's fields, with \"type\" its name"},
                    "packet": {"type": "string", "pattern": "^([0-9a-f]{2})+$", "description": "the MAVLink 2 packet, unsigned, in hex"},
                }),
            ),
        };
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.schema_name(),
            "type": "object",
            "required": required,
            "properties": properties,
        })
        .to_string()
    }
}

/// The channel and JSON of one record.
pub fn to_json(record: &WireRecord) -> (WireChannel, Vec<u8>) {
    let (channel, value) = match &record.frame {
        WireFrame::Can { id, extended, remote, len, data } => (
            WireChannel::Can,
            json!({
                "id": id, "extended": extended, "remote": remote, "dlc": len,
                "data": if *remote { &[] } else { &data[..usize::from(*len).min(8)] },
            }),
        ),
        WireFrame::Mavlink { sent, len, packet } => {
            (WireChannel::Mavlink, mavlink_json(*sent, &packet[..usize::from(*len)]))
        }
    };
    (channel, serde_json::to_vec(&value).unwrap_or_default())
}

/// A MAVLink 2 packet: 0xFD, payload length, two flag bytes, sequence, system and
/// component id, a 24-bit message id, the payload, the checksum.
fn mavlink_json(sent: bool, packet: &[u8]) -> Value {
    let hex: String = packet.iter().map(|b| format!("{b:02x}")).collect();
    let at = |i: usize| packet.get(i).copied().unwrap_or(0);
    let message_id = u32::from_le_bytes([at(7), at(8), at(9), 0]);
    let payload = packet.get(10..10 + usize::from(at(1))).unwrap_or(&[]);
    let message = MavMessage::parse(MavlinkVersion::V2, message_id, payload).ok();
    json!({
        "direction": if sent { "sent" } else { "received" },
        "system_id": at(5),
        "component_id": at(6),
        "sequence": (!sent).then_some(at(4)),
        "message_id": message_id,
        "name": message.as_ref().map(Message::message_name),
        "message": message,
        "packet": hex,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::MavHeader;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType};

    #[test]
    fn a_can_frame_is_its_id_flags_and_used_bytes() {
        let record = WireRecord {
            at_ns: 1,
            frame: WireFrame::Can {
                id: 0x2E,
                extended: false,
                remote: false,
                len: 4,
                data: [0, 0, 0x80, 0x3F, 9, 9, 9, 9],
            },
        };
        let (channel, bytes) = to_json(&record);
        assert_eq!(channel, WireChannel::Can);
        let v: Value = serde_json::from_slice(&bytes).unwrap();
        assert_eq!(
            v,
            json!({"id": 46, "extended": false, "remote": false, "dlc": 4, "data": [0, 0, 128, 63]})
        );
    }

    #[test]
    fn a_mavlink_packet_decodes_to_its_header_name_and_fields() {
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 15,
            mavtype: MavType::MAV_TYPE_GROUND_ROVER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let mut raw = mavlink::MAVLinkV2MessageRaw::new();
        raw.serialize_message(MavHeader { system_id: 1, component_id: 1, sequence: 42 }, &msg);
        let bytes = raw.raw_bytes();
        let mut packet = [0; ugv_backend::MAX_MAVLINK_PACKET];
        packet[..bytes.len()].copy_from_slice(bytes);
        let frame = WireFrame::Mavlink { sent: false, len: bytes.len() as u16, packet };
        let (channel, json) = to_json(&WireRecord { at_ns: 1, frame });
        assert_eq!(channel, WireChannel::Mavlink);
        let v: Value = serde_json::from_slice(&json).unwrap();
        assert_eq!(v["direction"], "received");
        assert_eq!((v["system_id"].clone(), v["sequence"].clone()), (json!(1), json!(42)));
        assert_eq!((v["message_id"].clone(), v["name"].clone()), (json!(0), json!("HEARTBEAT")));
        assert_eq!(v["message"]["custom_mode"], 15);
        assert_eq!(v["packet"].as_str().unwrap().len(), 2 * bytes.len());
        assert!(v["packet"].as_str().unwrap().starts_with("fd"));
    }

    #[test]
    fn an_unknown_message_keeps_its_header_and_bytes() {
        let mut packet = [0; ugv_backend::MAX_MAVLINK_PACKET];
        packet[..12].copy_from_slice(&[0xFD, 0, 0, 0, 7, 3, 4, 0x39, 0x30, 0, 0xAB, 0xCD]);
        let frame = WireFrame::Mavlink { sent: true, len: 12, packet };
        let (_, json) = to_json(&WireRecord { at_ns: 1, frame });
        let v: Value = serde_json::from_slice(&json).unwrap();
        assert_eq!(v["message_id"], 12345);
        assert_eq!((v["name"].clone(), v["sequence"].clone()), (Value::Null, Value::Null));
        assert_eq!(v["packet"], "fd000000070304393000abcd");
    }
}
