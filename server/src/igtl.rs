//! OpenIGTLink for 3D Slicer (`serve --igtl ADDR`, the usual port 18944):
//! each published snapshot goes to every connected client as three
//! version-1 messages, big-endian with the body's CRC-64 in the header: the
//! catheter tip's pose as TRANSFORM (`CathSenseTip`: translation the tip, mm;
//! rotation taking x to the tip's tangent), the centerline as POLYDATA
//! (`CathSenseCenterline`: its points and one line cell) and the estimated
//! contacts as POINT (`CathSenseContacts`: each locus, its force in the
//! name). Lengths in mm, as Slicer's RAS space.

use crate::pipeline::Published;
use nalgebra::{UnitQuaternion, Vector3};
use protocol::Snapshot;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::sync::watch;

/// The port OpenIGTLink servers listen on by convention.
pub const DEFAULT_PORT: u16 = 18944;
/// Header bytes of every message.
pub const HEADER_BYTES: usize = 58;
/// A client that accepts nothing for this long is dropped.
const SEND_TIMEOUT: Duration = Duration::from_secs(5);

pub const TIP_DEVICE: &str = "CathSenseTip";
pub const CENTERLINE_DEVICE: &str = "CathSenseCenterline";
pub const CONTACTS_DEVICE: &str = "CathSenseContacts";

/// CRC-64 with the ECMA-182 polynomial (0x42F0E1EBA9EA3693), initial value
/// 0, not reflected, no final XOR: OpenIGTLink's body checksum.
pub fn crc64(data: &[u8]) -> u64 {
    static TABLE: std::sync::OnceLock<[u64; 256]> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut table = [0u64; 256];
        for (k, entry) in table.iter_mut().enumerate() {
            let mut crc = (k as u64) << 56;
            for _ in 0..8 {
                crc = if crc & (1 << 63) != 0 {
                    (crc << 1) ^ 0x42F0_E1EB_A9EA_3693
                } else {
                    crc << 1
                };
            }
            *entry = crc;
        }
        table
    });
    data.iter().fold(0u64, |crc, &b| {
        table[(((crc >> 56) as u8) ^ b) as usize] ^ (crc << 8)
    })
}

/// `text` in a fixed field of `len` bytes, NUL-padded (cut if longer).
fn fixed(text: &str, len: usize) -> Vec<u8> {
    let mut field = text.as_bytes()[..text.len().min(len)].to_vec();
    field.resize(len, 0);
    field
}

/// A whole message: the 58-byte header (version 1, type, device name,
/// timestamp as seconds and 2^-32 fractions, body size, CRC-64) and `body`.
pub fn message(kind: &str, device: &str, unix_s: f64, body: &[u8]) -> Vec<u8> {
    let seconds = unix_s.max(0.0).floor();
    let fraction = ((unix_s.max(0.0) - seconds) * 4_294_967_296.0) as u64;
    let mut out = Vec::with_capacity(HEADER_BYTES + body.len());
    out.extend_from_slice(&1u16.to_be_bytes());
    out.extend(fixed(kind, 12));
    out.extend(fixed(device, 20));
    out.extend_from_slice(
        &(((seconds as u64) << 32) | fraction.min(u32::MAX as u64)).to_be_bytes(),
    );
    out.extend_from_slice(&(body.len() as u64).to_be_bytes());
    out.extend_from_slice(&crc64(body).to_be_bytes());
    out.extend_from_slice(body);
    out
}

fn f32s(values: impl IntoIterator<Item = f64>) -> Vec<u8> {
    values
        .into_iter()
        .flat_map(|v| (v as f32).to_be_bytes())
        .collect()
}

/// TRANSFORM: the rotation's columns then the translation (mm), 12 float32.
pub fn transform_body(rotation: &UnitQuaternion<f64>, translation_mm: &Vector3<f64>) -> Vec<u8> {
    let m = rotation.to_rotation_matrix();
    let m = m.matrix();
    let columns = (0..3).flat_map(|c| (0..3).map(move |r| m[(r, c)]));
    f32s(columns.chain(translation_mm.iter().copied()))
}

/// POLYDATA: the points (float32 mm) and one line cell through them all.
pub fn polydata_body(points_mm: &[[f64; 3]]) -> Vec<u8> {
    let n = points_mm.len() as u32;
    let line_bytes = 4 * (n + 1);
    let mut body = Vec::new();
    // points, vertices (count, bytes), lines, polygons, strips, attributes.
    for field in [n, 0, 0, 1, line_bytes, 0, 0, 0, 0, 0] {
        body.extend_from_slice(&field.to_be_bytes());
    }
    body.extend(f32s(points_mm.iter().flatten().copied()));
    body.extend_from_slice(&n.to_be_bytes());
    for k in 0..n {
        body.extend_from_slice(&k.to_be_bytes());
    }
    body
}

/// POINT: one 136-byte element per contact (name with its force, group,
/// RGBA, position mm, radius mm, owner).
pub fn points_body(contacts: &[protocol::ContactState]) -> Vec<u8> {
    let mut body = Vec::with_capacity(136 * contacts.len());
    for (k, c) in contacts.iter().enumerate() {
        let force = Vector3::from(c.force_n).norm();
        body.extend(fixed(&format!("contact {} ({force:.3} N)", k + 1), 64));
        body.extend(fixed("CathSense contacts", 32));
        body.extend_from_slice(&[248, 81, 73, 255]);
        body.extend(f32s(c.position_mm));
        body.extend(f32s([1.0 + 2.0 * force]));
        body.extend(fixed(CENTERLINE_DEVICE, 20));
    }
    body
}

/// The messages of one snapshot (none before a shape).
pub fn messages(snapshot: &Snapshot, unix_s: f64) -> Vec<Vec<u8>> {
    let Some(shape) = &snapshot.shape else {
        return Vec::new();
    };
    let points = &shape.centerline_mm;
    let Some(tip) = points.last() else {
        return Vec::new();
    };
    let tip = Vector3::from(*tip);
    let before = points
        .iter()
        .rev()
        .map(|p| Vector3::from(*p))
        .find(|p| (tip - p).norm() > 1.0)
        .unwrap_or(tip - Vector3::x());
    let rotation = crate::mcap_export::x_to(&(tip - before));
    vec![
        message(
            "TRANSFORM",
            TIP_DEVICE,
            unix_s,
            &transform_body(&rotation, &tip),
        ),
        message(
            "POLYDATA",
            CENTERLINE_DEVICE,
            unix_s,
            &polydata_body(points),
        ),
        message(
            "POINT",
            CONTACTS_DEVICE,
            unix_s,
            &points_body(&snapshot.contacts),
        ),
    ]
}

/// Serves OpenIGTLink on `listener` until the process stops: every client
/// gets each new snapshot's messages, latest only; a client that stops
/// reading is dropped.
pub async fn serve(listener: tokio::net::TcpListener, snapshots: watch::Receiver<Arc<Published>>) {
    loop {
        let Ok((mut stream, peer)) = listener.accept().await else {
            continue;
        };
        let _ = stream.set_nodelay(true);
        let mut snapshots = snapshots.clone();
        tokio::spawn(async move {
            tracing::info!("OpenIGTLink client {peer} connected");
            while snapshots.changed().await.is_ok() {
                let published = snapshots.borrow_and_update().clone();
                let Some(snapshot) = &published.snapshot else {
                    continue;
                };
                let bytes: Vec<u8> = messages(snapshot, crate::clock::now_unix_s()).concat();
                match tokio::time::timeout(SEND_TIMEOUT, stream.write_all(&bytes)).await {
                    Ok(Ok(())) => {}
                    _ => break,
                }
            }
            tracing::info!("OpenIGTLink client {peer} left");
        });
    }
}

/// Binds `addr` for OpenIGTLink, saying where.
pub async fn bind(addr: SocketAddr) -> Result<tokio::net::TcpListener, String> {
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| format!("--igtl {addr}: cannot listen: {e}"))?;
    Ok(listener)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_is_crc64_ecma_182() {
        // The standard check value of CRC-64/ECMA-182 over "123456789".
        assert_eq!(crc64(b"123456789"), 0x6C40_DF5F_0B49_7347);
        assert_eq!(crc64(b""), 0);
    }

    #[test]
    fn a_header_is_58_bytes_naming_type_device_and_body() {
        let m = message("TRANSFORM", TIP_DEVICE, 1.5, &[0u8; 48]);
        assert_eq!(m.len(), HEADER_BYTES + 48);
        assert_eq!(&m[0..2], &[0, 1]);
        assert_eq!(&m[2..11], b"TRANSFORM");
        assert_eq!(m[11], 0);
        assert_eq!(&m[14..26], TIP_DEVICE.as_bytes());
        let stamp = u64::from_be_bytes(m[34..42].try_into().unwrap());
        assert_eq!(stamp >> 32, 1);
        assert_eq!(stamp & 0xFFFF_FFFF, 1 << 31);
        assert_eq!(u64::from_be_bytes(m[42..50].try_into().unwrap()), 48);
    }

    #[test]
    fn polydata_has_every_point_and_one_line_through_them() {
        let body = polydata_body(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 1.0, 0.0]]);
        let u32_at = |k: usize| u32::from_be_bytes(body[4 * k..4 * k + 4].try_into().unwrap());
        assert_eq!((u32_at(0), u32_at(3), u32_at(4)), (3, 1, 16));
        assert_eq!(body.len(), 40 + 36 + 16);
    }
}
