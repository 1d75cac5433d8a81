//! The patient robot's serial protocol, version 1 (the thesis defines none).
//!
//! ASCII lines, NMEA-style, so firmware can build and check them without a
//! parser library and an operator can read them on a terminal:
//! `$CSR1,<TYPE>,<fields...>*HH\n` where `CSR1` names the protocol and its
//! version and `HH` is the XOR of every byte between `$` and `*`, in hex.
//! Numbers are decimal; lengths in mm, angles in deg, times in ms.
//!
//! Host to robot:
//! - `MOVE,<seq>,<insertion_mm>,<rotation_deg>`: position targets (the
//!   robot ramps to them within its velocity limits);
//! - `STOP,<seq>`: emergency stop (axes hold, fault flag set until RESET);
//! - `RESET,<seq>`: clear the e-stop.
//!
//! Robot to host:
//! - `POS,<time_ms>,<insertion_mm>,<rotation_deg>,<flags>` at 100 Hz, encoder
//!   positions (0.01 mm, 0.1 deg counts); flags: 1 moving, 2 e-stop, 4 fault,
//!   8 at a travel limit;
//! - `ACK,<seq>` or `NAK,<seq>,<reason>` for each command.

/// Protocol name and version in every line.
pub const PROTOCOL: &str = "CSR1";

pub const FLAG_MOVING: u32 = 1;
pub const FLAG_ESTOP: u32 = 2;
pub const FLAG_FAULT: u32 = 4;
pub const FLAG_LIMIT: u32 = 8;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    Move {
        seq: u32,
        insertion_mm: f64,
        rotation_deg: f64,
    },
    Stop {
        seq: u32,
    },
    Reset {
        seq: u32,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    Position {
        time_ms: u64,
        insertion_mm: f64,
        rotation_deg: f64,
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
use crate::serial::{field as number, finite_field as finite, reason_text};

/// A full line (with `\n`) for the comma-separated fields after the version.
pub fn line(fields: &[String]) -> String {
    crate::serial::frame(PROTOCOL, fields)
}

/// The fields after the version of a checked line.
fn fields(text: &str) -> Result<Vec<&str>, WireError> {
    crate::serial::unframe(PROTOCOL, text)
}

impl Command {
    pub fn encode(&self) -> String {
        match *self {
            Command::Move {
                seq,
                insertion_mm,
                rotation_deg,
            } => line(&[
                "MOVE".into(),
                seq.to_string(),
                format!("{insertion_mm:.3}"),
                format!("{rotation_deg:.2}"),
            ]),
            Command::Stop { seq } => line(&["STOP".into(), seq.to_string()]),
            Command::Reset { seq } => line(&["RESET".into(), seq.to_string()]),
        }
    }

    pub fn decode(text: &str) -> Result<Command, WireError> {
        let f = fields(text)?;
        match f.first().copied() {
            Some("MOVE") => Ok(Command::Move {
                seq: number(&f, 1)?,
                insertion_mm: finite(&f, 2)?,
                rotation_deg: finite(&f, 3)?,
            }),
            Some("STOP") => Ok(Command::Stop {
                seq: number(&f, 1)?,
            }),
            Some("RESET") => Ok(Command::Reset {
                seq: number(&f, 1)?,
            }),
            other => Err(WireError::Type(other.unwrap_or("").into())),
        }
    }
}

impl Report {
    pub fn encode(&self) -> String {
        match self {
            Report::Position {
                time_ms,
                insertion_mm,
                rotation_deg,
                flags,
            } => line(&[
                "POS".into(),
                time_ms.to_string(),
                format!("{insertion_mm:.2}"),
                format!("{rotation_deg:.1}"),
                flags.to_string(),
            ]),
            Report::Ack { seq } => line(&["ACK".into(), seq.to_string()]),
            Report::Nak { seq, reason } => {
                line(&["NAK".into(), seq.to_string(), reason_text(reason)])
            }
        }
    }

    pub fn decode(text: &str) -> Result<Report, WireError> {
        let f = fields(text)?;
        match f.first().copied() {
            Some("POS") => Ok(Report::Position {
                time_ms: number(&f, 1)?,
                insertion_mm: finite(&f, 2)?,
                rotation_deg: finite(&f, 3)?,
                flags: number(&f, 4)?,
            }),
            Some("ACK") => Ok(Report::Ack {
                seq: number(&f, 1)?,
            }),
            Some("NAK") => Ok(Report::Nak {
                seq: number(&f, 1)?,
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
    fn lines_round_trip_and_damage_is_caught() {
        let c = Command::Move {
            seq: 7,
            insertion_mm: 123.456,
            rotation_deg: -45.5,
        };
        let text = c.encode();
        assert!(text.starts_with("$CSR1,MOVE,7,123.456,-45.50*"), "{text}");
        assert_eq!(Command::decode(&text).unwrap(), c);
        let r = Report::Position {
            time_ms: 1500,
            insertion_mm: 12.34,
            rotation_deg: 90.0,
            flags: FLAG_MOVING,
        };
        assert_eq!(Report::decode(&r.encode()).unwrap(), r);
        // One flipped digit breaks the checksum.
        let bad = text.replace("123.456", "123.457");
        assert!(matches!(
            Command::decode(&bad),
            Err(WireError::Checksum { .. })
        ));
        assert!(matches!(
            Command::decode("MOVE,1,2,3"),
            Err(WireError::Framing)
        ));
        let wrong_type = line(&["JUMP".into(), "1".into()]);
        assert!(matches!(
            Command::decode(&wrong_type),
            Err(WireError::Type(_))
        ));
        let nan = line(&["MOVE".into(), "1".into(), "NaN".into(), "0".into()]);
        assert!(matches!(
            Command::decode(&nan),
            Err(WireError::Field { index: 2, .. })
        ));
    }

    #[test]
    fn random_bytes_never_panic_the_parsers() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for _ in 0..20_000 {
            let len = rng.random_range(0..60);
            let bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
            let text = String::from_utf8_lossy(&bytes);
            let _ = Command::decode(&text);
            let _ = Report::decode(&text);
            // Mutations of valid lines, too.
            let mut valid = Report::Position {
                time_ms: 1,
                insertion_mm: 2.0,
                rotation_deg: 3.0,
                flags: 0,
            }
            .encode()
            .into_bytes();
            let k = rng.random_range(0..valid.len());
            valid[k] = rng.random();
            let _ = Report::decode(&String::from_utf8_lossy(&valid));
        }
    }
}
