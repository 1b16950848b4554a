//! The MAVLink parameter protocol over [`crate::service::params`]: PARAM_REQUEST_LIST answers every
//! parameter as PARAM_VALUE (REAL32, `param_index` in [`PARAMS`] order, `param_count`),
//! PARAM_REQUEST_READ one (by name, or by index when `param_index` ≥ 0), and PARAM_SET is
//! answered with the value in force afterwards: the new one, or, when refused, the old one,
//! as ArduPilot and PX4 answer (the ground station then shows the refusal's STATUSTEXT).
//! ArduPilot Rover's name for a parameter ([`ALIASES`], e.g. CRUISE_SPEED for WP_SPEED) reads
//! and sets ours, and is answered under the name asked for, as a ground station waits for it.

use mavlink::dialects::common::{MavMessage, MavParamType, PARAM_VALUE_DATA};

use crate::core::tunables::ALIASES;
use crate::service::params::{PARAMS, Tunables, index_of};

/// A parameter request for us.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamRequest {
    /// Every parameter.
    List,
    /// One parameter, by index, answered under the name asked for.
    Read(usize, &'static str),
    /// Set one parameter, answered under the name asked for.
    Set(usize, &'static str, f64),
    /// A read or set of a name (or index) we do not have.
    Unknown(String),
}

/// The parameter called `id` (ours or its ArduPilot alias), and the name to answer under.
fn name_or_unknown(id: &mavlink::types::CharArray<16>) -> Result<(usize, &'static str), String> {
    let name = id.to_str().unwrap_or("").trim_end_matches('\0');
    let ours = |i: usize| (i, PARAMS[i].name);
    let alias = || {
        let (theirs, ours) =
            ALIASES.iter().find(|(theirs, _)| theirs.eq_ignore_ascii_case(name))?;
        Some((index_of(ours)?, *theirs))
    };
    index_of(name).map(ours).or_else(alias).ok_or_else(|| name.to_string())
}

/// The parameter request in `msg`, if it is one addressed to `own` (system, component;
/// component 0 is every component).
pub fn request(msg: &MavMessage, own: (u8, u8)) -> Option<ParamRequest> {
    let ours =
        |system: u8, component: u8| system == own.0 && (component == 0 || component == own.1);
    match msg {
        MavMessage::PARAM_REQUEST_LIST(m) if ours(m.target_system, m.target_component) => {
            Some(ParamRequest::List)
        }
        MavMessage::PARAM_REQUEST_READ(m) if ours(m.target_system, m.target_component) => {
            let by = match usize::try_from(m.param_index) {
                Ok(i) if i < PARAMS.len() => Ok((i, PARAMS[i].name)),
                Ok(i) => Err(format!("index {i}")),
                Err(_) => name_or_unknown(&m.param_id),
            };
            Some(by.map_or_else(ParamRequest::Unknown, |(i, name)| ParamRequest::Read(i, name)))
        }
        MavMessage::PARAM_SET(m) if ours(m.target_system, m.target_component) => {
            let value = f64::from(m.param_value);
            Some(
                name_or_unknown(&m.param_id).map_or_else(ParamRequest::Unknown, |(i, name)| {
                    ParamRequest::Set(i, name, value)
                }),
            )
        }
        _ => None,
    }
}

/// PARAM_VALUE of parameter `index` with the values `t`, under `name` (its own, or the
/// alias it was asked by).
pub fn value(t: &Tunables, index: usize, name: &str) -> MavMessage {
    MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: t.get(index) as f32,
        param_count: PARAMS.len() as u16,
        param_index: index as u16,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::common::{
        PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
    };

    use super::*;

    const OWN: (u8, u8) = (1, 1);

    fn set(name: &str, value: f32, target_system: u8) -> MavMessage {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    #[test]
    fn requests_are_read_by_name_or_index_and_only_when_addressed_to_us() {
        let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 0,
        });
        assert_eq!(request(&list, OWN), Some(ParamRequest::List));
        assert_eq!(request(&list, (2, 1)), None, "another system's");
        let read = |param_index: i16, name: &str| {
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
            })
        };
        assert_eq!(request(&read(-1, "K2"), OWN), Some(ParamRequest::Read(1, "K2")));
        assert_eq!(request(&read(3, "ignored"), OWN), Some(ParamRequest::Read(3, "K4")));
        let wp_speed = index_of("WP_SPEED").unwrap();
        let alias = Some(ParamRequest::Read(wp_speed, "CRUISE_SPEED"));
        assert_eq!(request(&read(-1, "CRUISE_SPEED"), OWN), alias, "ArduPilot's name");
        assert_eq!(
            request(&set("CRUISE_SPEED", 0.4, 1), OWN),
            Some(ParamRequest::Set(wp_speed, "CRUISE_SPEED", 0.4f32 as f64))
        );
        assert_eq!(request(&read(99, ""), OWN), Some(ParamRequest::Unknown("index 99".into())));
        assert_eq!(
            request(&set("GAMMA1", 12.0, 1), OWN),
            Some(ParamRequest::Set(9, "GAMMA1", 12.0))
        );
        assert_eq!(request(&set("NOPE", 1.0, 1), OWN), Some(ParamRequest::Unknown("NOPE".into())));
        assert_eq!(request(&set("K1", 1.0, 42), OWN), None);
        let n = request(&set("K1", f32::NAN, 1), OWN);
        assert!(
            matches!(n, Some(ParamRequest::Set(0, _, v)) if v.is_nan()),
            "NaN reaches validation"
        );
    }

    #[test]
    fn a_value_names_its_parameter_index_and_count() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/sim.toml");
        let t = crate::config::Config::load(path.as_ref()).unwrap().tunables();
        let MavMessage::PARAM_VALUE(v) = value(&t, 15, PARAMS[15].name) else { panic!() };
        assert_eq!(v.param_id.to_str().unwrap().trim_end_matches('\0'), "TELEOP_YAW_RATE");
        assert_eq!((v.param_index, v.param_count), (15, PARAMS.len() as u16));
        assert_eq!(f64::from(v.param_value), t.teleop.max_angular_rate_radps as f32 as f64);
    }
}
