//! The MiCarp datagram, version 1 (the thesis defines none): one UDP
//! datagram per board sample, 44 bytes, little-endian, easy to fill on a
//! microcontroller:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `MCRP` |
//! | 4 | 1 | version (1) |
//! | 5 | 1 | board (1 or 2) |
//! | 6 | 1 | flags: bit 0 gyro present |
//! | 7 | 1 | reserved (0) |
//! | 8 | 4 | sequence number, u32, +1 per datagram of this board |
//! | 12 | 4 | board time, u32 microseconds (wraps after 71 min) |
//! | 16 | 12 | acceleration x, y, z, f32, g, board frame |
//! | 28 | 12 | angular rate x, y, z, f32, rad/s, board frame (0 without gyro) |
//! | 40 | 2 | grasp pressure sensor, u16, mV (board 1; 0 on board 2) |
//! | 42 | 2 | CRC-16/CCITT-FALSE of bytes 0..42 |

/// Datagram length, bytes.
pub const DATAGRAM_LEN: usize = 44;
const MAGIC: &[u8; 4] = b"MCRP";
const VERSION: u8 = 1;

/// One board's sample as sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSample {
    pub board: u8,
    pub seq: u32,
    pub time_us: u32,
    pub accel_g: [f32; 3],
    pub gyro_rad_s: Option<[f32; 3]>,
    pub pressure_mv: u16,
}

/// Why a datagram was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("datagram of {0} bytes, expected {DATAGRAM_LEN}")]
    Length(usize),
    #[error("not a MiCarp datagram (bad magic)")]
    Magic,
    #[error("unsupported version {0}")]
    Version(u8),
    #[error("board {0} is not 1 or 2")]
    Board(u8),
    #[error("checksum mismatch")]
    Checksum,
}

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

impl BoardSample {
    pub fn encode(&self) -> [u8; DATAGRAM_LEN] {
        let mut out = [0u8; DATAGRAM_LEN];
        out[0..4].copy_from_slice(MAGIC);
        out[4] = VERSION;
        out[5] = self.board;
        out[6] = u8::from(self.gyro_rad_s.is_some());
        out[8..12].copy_from_slice(&self.seq.to_le_bytes());
        out[12..16].copy_from_slice(&self.time_us.to_le_bytes());
        for k in 0..3 {
            out[16 + 4 * k..20 + 4 * k].copy_from_slice(&self.accel_g[k].to_le_bytes());
            let w = self.gyro_rad_s.map_or(0.0, |w| w[k]);
            out[28 + 4 * k..32 + 4 * k].copy_from_slice(&w.to_le_bytes());
        }
        out[40..42].copy_from_slice(&self.pressure_mv.to_le_bytes());
        let crc = crc16(&out[..42]);
        out[42..44].copy_from_slice(&crc.to_le_bytes());
        out
    }

    pub fn decode(bytes: &[u8]) -> Result<BoardSample, WireError> {
        if bytes.len() != DATAGRAM_LEN {
            return Err(WireError::Length(bytes.len()));
        }
        if &bytes[0..4] != MAGIC {
            return Err(WireError::Magic);
        }
        if bytes[4] != VERSION {
            return Err(WireError::Version(bytes[4]));
        }
        if u16::from_le_bytes([bytes[42], bytes[43]]) != crc16(&bytes[..42]) {
            return Err(WireError::Checksum);
        }
        let board = bytes[5];
        if board != 1 && board != 2 {
            return Err(WireError::Board(board));
        }
        let f = |i: usize| f32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        Ok(BoardSample {
            board,
            seq: u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]),
            time_us: u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]),
            accel_g: [f(16), f(20), f(24)],
            gyro_rad_s: (bytes[6] & 1 != 0).then(|| [f(28), f(32), f(36)]),
            pressure_mv: u16::from_le_bytes([bytes[40], bytes[41]]),
        })
    }
}

/// The two boards' datagrams of one wristband sample, as the firmware sends
/// them: sequence number `seq` on both, board 2 stamped `board2_lag_us`
/// after board 1 (the boards sample independently).
pub fn encode_pair(
    sample: &crate::input::ImuSample,
    seq: u32,
    board2_lag_us: u32,
) -> [[u8; DATAGRAM_LEN]; 2] {
    let f = |v: [f64; 3]| v.map(|x| x as f32);
    let time_us = (sample.t_s * 1e6) as u32;
    let board1 = BoardSample {
        board: 1,
        seq,
        time_us,
        accel_g: f(sample.a1_g),
        gyro_rad_s: sample.w1_rad_s.map(f),
        pressure_mv: (sample.pressure_v * 1e3)
            .round()
            .clamp(0.0, u16::MAX as f64) as u16,
    };
    let board2 = BoardSample {
        board: 2,
        seq,
        time_us: time_us.wrapping_add(board2_lag_us),
        accel_g: f(sample.a2_g),
        gyro_rad_s: sample.w2_rad_s.map(f),
        pressure_mv: 0,
    };
    [board1.encode(), board2.encode()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let s = BoardSample {
            board: 2,
            seq: 7,
            time_us: 123_456,
            accel_g: [0.1, -0.2, 0.97],
            gyro_rad_s: Some([0.01, 0.0, -1.5]),
            pressure_mv: 0,
        };
        let bytes = s.encode();
        assert_eq!(BoardSample::decode(&bytes), Ok(s));
        assert_eq!(
            crc16(b"123456789"),
            0x29B1,
            "CRC-16/CCITT-FALSE check value"
        );
        let mut bad = bytes;
        bad[20] ^= 1;
        assert_eq!(BoardSample::decode(&bad), Err(WireError::Checksum));
        assert_eq!(
            BoardSample::decode(&bytes[..40]),
            Err(WireError::Length(40))
        );
        let mut magic = bytes;
        magic[0] = b'X';
        assert_eq!(BoardSample::decode(&magic), Err(WireError::Magic));
    }
}
