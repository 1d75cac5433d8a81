//! TorMag's serial protocol, version 1 (the thesis defines none), framed
//! like the robot's (`serial::frame`): `$TMG1,<TYPE>,<fields...>*HH\n`.
//!
//! Host to TorMag:
//! - `SEP,<seq>,<separation_mm>`: magnet-separation set-point (the firmware
//!   runs the separation PID at 173 Hz);
//! - `PARK,<seq>`: to the widest separation, the lowest resistance.
//!
//! TorMag to host, at 173 Hz:
//! - `ST,<time_ms>,<separation_mm>,<torque_mNm>,<flags>`: measured separation
//!   and roller torque; flags: 1 moving, 2 fault, 4 at a travel limit;
//! - `ACK,<seq>` or `NAK,<seq>,<reason>`.

use crate::serial::{frame, unframe};

pub const PROTOCOL: &str = "TMG1";
pub const FLAG_MOVING: u32 = 1;
pub const FLAG_FAULT: u32 = 2;
pub const FLAG_LIMIT: u32 = 4;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    Separation { seq: u32, separation_mm: f64 },
    Park { seq: u32 },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    Status {
        time_ms: u64,
        separation_mm: f64,
        torque_mnm: f64,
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

pub use crate::serial::LineError as WireError;
use crate::serial::{field as value, finite_field as finite, reason_text};

fn fields(text: &str) -> Result<Vec<&str>, WireError> {
    unframe(PROTOCOL, text)
}

impl Command {
    pub fn encode(&self) -> String {
        match *self {
            Command::Separation { seq, separation_mm } => frame(
                PROTOCOL,
                &["SEP".into(), seq.to_string(), format!("{separation_mm:.3}")],
            ),
            Command::Park { seq } => frame(PROTOCOL, &["PARK".into(), seq.to_string()]),
        }
    }

    pub fn decode(text: &str) -> Result<Command, WireError> {
        let f = fields(text)?;
        match f.first().copied() {
            Some("SEP") => Ok(Command::Separation {
                seq: value(&f, 1)?,
                separation_mm: finite(&f, 2)?,
            }),
            Some("PARK") => Ok(Command::Park { seq: value(&f, 1)? }),
            other => Err(WireError::Type(other.unwrap_or("").into())),
        }
    }
}

impl Report {
    pub fn encode(&self) -> String {
        match self {
            Report::Status {
                time_ms,
                separation_mm,
                torque_mnm,
                flags,
            } => frame(
                PROTOCOL,
                &[
                    "ST".into(),
                    time_ms.to_string(),
                    format!("{separation_mm:.3}"),
                    format!("{torque_mnm:.2}"),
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
        let f = fields(text)?;
        match f.first().copied() {
            Some("ST") => Ok(Report::Status {
                time_ms: value(&f, 1)?,
                separation_mm: finite(&f, 2)?,
                torque_mnm: finite(&f, 3)?,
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
        let c = Command::Separation {
            seq: 3,
            separation_mm: 61.25,
        };
        assert_eq!(Command::decode(&c.encode()).unwrap(), c);
        let r = Report::Status {
            time_ms: 9,
            separation_mm: 61.25,
            torque_mnm: 40.5,
            flags: FLAG_MOVING,
        };
        assert_eq!(Report::decode(&r.encode()).unwrap(), r);
        assert!(matches!(
            Report::decode(&r.encode().replace("40.50", "40.51")),
            Err(WireError::Checksum { .. })
        ));
        let robot_line = crate::robot::wire::Command::Stop { seq: 1 }.encode();
        assert_eq!(
            Command::decode(&robot_line),
            Err(WireError::Framing),
            "another device's protocol"
        );
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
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
