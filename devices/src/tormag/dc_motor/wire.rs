//! The DC-motor driver's serial protocol, version 1 (the thesis used a
//! Phidgets current sensor and a motor controller on USB and defines none),
//! framed like the robot's and TorMag's (`serial::frame`):
//! `$DCM1,<TYPE>,<fields...>*HH\n`. The driver runs the PI current loop at
//! 1 kHz on its own current sensor; the host sends current set-points.
//!
//! Host to driver:
//! - `CUR,<seq>,<current_mA>`: current set-point (signed; positive resists
//!   insertion);
//! - `OFF,<seq>`: zero current, bridge disabled.
//!
//! Driver to host, at 200 Hz:
//! - `ST,<time_ms>,<current_mA>,<roller_speed_rad_s>,<flags>`: measured
//!   current and roller speed; flags: 1 at the supply-voltage limit, 2 fault,
//!   4 disabled (off, or its 300 ms watchdog found no set-point);
//! - `ACK,<seq>` or `NAK,<seq>,<reason>`.
//!
//! Firmware contract: a set-point older than 300 ms disables the bridge
//! (zero current), so a host that dies cannot leave a force on the roller.

use crate::serial::{field as value, finite_field as finite, frame, reason_text, unframe};

pub use crate::serial::LineError as WireError;

pub const PROTOCOL: &str = "DCM1";
pub const FLAG_SATURATED: u32 = 1;
pub const FLAG_FAULT: u32 = 2;
pub const FLAG_DISABLED: u32 = 4;
/// The driver's set-point watchdog, ms.
pub const WATCHDOG_MS: u64 = 300;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    Current { seq: u32, current_ma: f64 },
    Off { seq: u32 },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    Status {
        time_ms: u64,
        current_ma: f64,
        roller_speed_rad_s: f64,
        flags: u32,
    },
    Ack {
        seq: u32,
    },
    Nak {
        seq: u32,
        reason: String,
    },
}

impl Command {
    pub fn encode(&self) -> String {
        match *self {
            Command::Current { seq, current_ma } => frame(
                PROTOCOL,
                &["CUR".into(), seq.to_string(), format!("{current_ma:.1}")],
            ),
            Command::Off { seq } => frame(PROTOCOL, &["OFF".into(), seq.to_string()]),
        }
    }

    pub fn decode(text: &str) -> Result<Command, WireError> {
        let f = unframe(PROTOCOL, text)?;
        match f.first().copied() {
            Some("CUR") => Ok(Command::Current {
                seq: value(&f, 1)?,
                current_ma: finite(&f, 2)?,
            }),
            Some("OFF") => Ok(Command::Off { seq: value(&f, 1)? }),
            other => Err(WireError::Type(other.unwrap_or("").into())),
        }
    }
}

impl Report {
    pub fn encode(&self) -> String {
        match self {
            Report::Status {
                time_ms,
                current_ma,
                roller_speed_rad_s,
                flags,
            } => frame(
                PROTOCOL,
                &[
                    "ST".into(),
                    time_ms.to_string(),
                    format!("{current_ma:.1}"),
                    format!("{roller_speed_rad_s:.4}"),
                    flags.to_string(),
                ],
            ),
            Report::Ack { seq } => frame(PROTOCOL, &["ACK".into(), seq.to_string()]),
            Report::Nak { seq, reason } => frame(
                PROTOCOL,
                &["NAK".into(), seq.to_string(), reason_text(reason)],
            ),
        }
    }

    pub fn decode(text: &str) -> Result<Report, WireError> {
        let f = unframe(PROTOCOL, text)?;
        match f.first().copied() {
            Some("ST") => Ok(Report::Status {
                time_ms: value(&f, 1)?,
                current_ma: finite(&f, 2)?,
                roller_speed_rad_s: finite(&f, 3)?,
                flags: value(&f, 4)?,
            }),
            Some("ACK") => Ok(Report::Ack { seq: value(&f, 1)? }),
            Some("NAK") => Ok(Report::Nak {
                seq: value(&f, 1)?,
                reason: f.get(2).unwrap_or(&"").to_string(),
            }),
            other => Err(WireError::Type(other.unwrap_or("").into())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn lines_round_trip_damage_is_caught_and_random_bytes_never_panic() {
        let c = Command::Current {
            seq: 4,
            current_ma: -968.5,
        };
        assert_eq!(Command::decode(&c.encode()).unwrap(), c);
        assert_eq!(
            Command::decode(&Command::Off { seq: 5 }.encode()).unwrap(),
            Command::Off { seq: 5 }
        );
        let r = Report::Status {
            time_ms: 12,
            current_ma: 968.5,
            roller_speed_rad_s: 0.5,
            flags: FLAG_SATURATED,
        };
        assert_eq!(Report::decode(&r.encode()).unwrap(), r);
        assert!(matches!(
            Report::decode(&r.encode().replace("968.5", "968.6")),
            Err(WireError::Checksum { .. })
        ));
        let tormag = crate::tormag::wire::Command::Park { seq: 1 }.encode();
        assert_eq!(Command::decode(&tormag), Err(WireError::Framing));
        let e = Command::decode(&frame(PROTOCOL, &["CUR".into(), "1".into(), "NaN".into()]))
            .unwrap_err();
        assert!(e.to_string().contains("field 2"), "{e}");
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for _ in 0..20_000 {
            let mut bytes = r.encode().into_bytes();
            let k = rng.random_range(0..bytes.len());
            bytes[k] = rng.random();
            let _ = Report::decode(&String::from_utf8_lossy(&bytes));
            let noise: Vec<u8> = (0..rng.random_range(0..50)).map(|_| rng.random()).collect();
            let _ = Command::decode(&String::from_utf8_lossy(&noise));
        }
    }
}
