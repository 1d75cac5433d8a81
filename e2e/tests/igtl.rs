//! `serve --igtl`: an OpenIGTLink client written here, independently of the
//! server's code (its own bitwise CRC-64/ECMA-182), receives each message
//! type 3D Slicer reads: the tip's TRANSFORM, the centerline's POLYDATA and
//! the contacts' POINT, with valid headers and checksums.

use e2e::Server;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tokio::io::AsyncReadExt;

/// CRC-64/ECMA-182 bit by bit: polynomial 0x42F0E1EBA9EA3693, initial 0.
fn crc64_bitwise(data: &[u8]) -> u64 {
    let mut crc = 0u64;
    for &byte in data {
        crc ^= (byte as u64) << 56;
        for _ in 0..8 {
            crc = if crc >> 63 == 1 {
                (crc << 1) ^ 0x42F0_E1EB_A9EA_3693
            } else {
                crc << 1
            };
        }
    }
    crc
}

fn text(field: &[u8]) -> String {
    String::from_utf8_lossy(field)
        .trim_end_matches('\0')
        .to_string()
}

fn f32_at(body: &[u8], k: usize) -> f32 {
    f32::from_be_bytes(body[4 * k..4 * k + 4].try_into().unwrap())
}

fn u32_at(body: &[u8], k: usize) -> u32 {
    u32::from_be_bytes(body[4 * k..4 * k + 4].try_into().unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slicer_client_receives_transform_polydata_and_point_messages() {
    assert_eq!(crc64_bitwise(b"123456789"), 0x6C40_DF5F_0B49_7347);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let igtl = format!("127.0.0.1:{port}");
    let _server = Server::start("igtl", &["--igtl", &igtl]);
    let mut stream = tokio::net::TcpStream::connect(&igtl).await.unwrap();
    let mut seen: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline && seen.values().map(Vec::len).sum::<usize>() < 30 {
        let mut header = [0u8; 58];
        stream.read_exact(&mut header).await.unwrap();
        assert_eq!(u16::from_be_bytes([header[0], header[1]]), 1, "version 1");
        let kind = text(&header[2..14]);
        let device = text(&header[14..34]);
        let stamp = u64::from_be_bytes(header[34..42].try_into().unwrap());
        assert!(
            (stamp >> 32) > 1_600_000_000,
            "Unix seconds in the timestamp"
        );
        let size = u64::from_be_bytes(header[42..50].try_into().unwrap()) as usize;
        let crc = u64::from_be_bytes(header[50..58].try_into().unwrap());
        let mut body = vec![0u8; size];
        stream.read_exact(&mut body).await.unwrap();
        assert_eq!(crc, crc64_bitwise(&body), "{kind} {device}: CRC");
        assert!(device.starts_with("CathSense"), "{device}");
        seen.entry(kind).or_default().push(body);
    }
    for kind in ["TRANSFORM", "POLYDATA", "POINT"] {
        assert!(seen.contains_key(kind), "no {kind}: {:?}", seen.keys());
    }
    // The tip's pose: a rotation (orthonormal columns) and the translation
    // at the centerline's last point.
    let transform = seen["TRANSFORM"].last().unwrap();
    assert_eq!(transform.len(), 48);
    for c in 0..3 {
        let norm: f32 = (0..3).map(|r| f32_at(transform, 3 * c + r).powi(2)).sum();
        assert!((norm - 1.0).abs() < 1e-4, "column {c}: {norm}");
    }
    let polydata = seen["POLYDATA"].last().unwrap();
    let n = u32_at(polydata, 0) as usize;
    assert!(n > 10, "{n} points");
    assert_eq!(
        (u32_at(polydata, 3), u32_at(polydata, 4) as usize),
        (1, 4 * (n + 1))
    );
    let line = 10 + 3 * n;
    assert_eq!(
        u32_at(polydata, line) as usize,
        n,
        "one line through every point"
    );
    assert_eq!(polydata.len(), 4 * (line + 1 + n));
    let points: Vec<f32> = (0..3 * n).map(|k| f32_at(polydata, 10 + k)).collect();
    let spans = |axis: usize| {
        let v: Vec<f32> = points.iter().skip(axis).step_by(3).copied().collect();
        v.iter().copied().fold(f32::MIN, f32::max) - v.iter().copied().fold(f32::MAX, f32::min)
    };
    assert!(
        (0..3).map(spans).fold(0.0, f32::max) > 20.0,
        "a catheter tens of mm long"
    );
    // POINT elements are 136 bytes; the sample's frames carry contacts.
    let points_body = seen["POINT"]
        .iter()
        .find(|b| !b.is_empty())
        .expect("a frame with contacts");
    assert_eq!(points_body.len() % 136, 0);
    assert!(
        text(&points_body[0..64]).starts_with("contact 1 ("),
        "{}",
        text(&points_body[0..64])
    );
}
