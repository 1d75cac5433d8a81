//! Every parser that takes bytes from outside, fuzzed: arbitrary input and
//! single corruptions of valid messages never panic; each gets a clear
//! error, and what is accepted is what was sent. Bounded for CI
//! (proptest's default case count); `PROPTEST_CASES=100000 cargo test -p
//! devices --test wire_inputs` runs them long.

use devices::input::{parse_frames, parse_imu, parse_truth};
use devices::micarp::calibration::MicarpCalibration;
use devices::micarp::wire::{BoardSample, DATAGRAM_LEN};
use devices::reference::csv;
use devices::reference::netft::{RdtRecord, RdtRequest};
use devices::robot::wire as csr1;
use devices::tormag::dc_motor::wire as dcm1;
use devices::tormag::wire as tmg1;
use estimators::synthetic::corrupted_text as corrupted;
use proptest::prelude::*;

fn finite_mm() -> impl Strategy<Value = f64> {
    -2000.0f64..2000.0
}

proptest! {
    /// MiCarp datagrams: any bytes are refused or decoded without a panic;
    /// a sample survives its encoding; any one corrupted byte is refused
    /// (the CRC-16 catches every single-byte error).
    #[test]
    fn micarp_datagrams(
        bytes in proptest::collection::vec(any::<u8>(), 0..96),
        board in 1u8..=2,
        seq in any::<u32>(),
        accel in proptest::array::uniform3(-16.0f32..16.0),
        gyro in proptest::option::of(proptest::array::uniform3(-30.0f32..30.0)),
        pressure in any::<u16>(),
        at in 0usize..DATAGRAM_LEN,
        flip in 1u8..=255,
    ) {
        let _ = BoardSample::decode(&bytes);
        let sample = BoardSample {
            board,
            seq,
            time_us: seq.wrapping_mul(33),
            accel_g: accel,
            gyro_rad_s: gyro,
            pressure_mv: pressure,
        };
        let mut datagram = sample.encode();
        prop_assert_eq!(BoardSample::decode(&datagram), Ok(sample));
        prop_assert!(BoardSample::decode(&datagram[..DATAGRAM_LEN - 1]).is_err());
        datagram[at] ^= flip;
        let refused = BoardSample::decode(&datagram);
        prop_assert!(refused.is_err(), "byte {} ^ {} accepted: {:?}", at, flip, refused);
    }

    /// Net F/T RDT requests and records: any bytes decode or are refused;
    /// valid ones round-trip.
    #[test]
    fn netft_rdt(
        bytes in proptest::collection::vec(any::<u8>(), 0..64),
        counts in proptest::array::uniform6(any::<i32>()),
        seq in any::<u32>(),
    ) {
        let _ = RdtRequest::decode(&bytes);
        let _ = RdtRecord::decode(&bytes);
        let record = RdtRecord { rdt_sequence: seq, ft_sequence: seq ^ 7, status: 0, counts };
        prop_assert_eq!(RdtRecord::decode(&record.encode()), Some(record));
        let request = RdtRequest { command: 2, sample_count: seq };
        prop_assert_eq!(RdtRequest::decode(&request.encode()), Some(request));
    }

    /// CSR1 (robot) lines: arbitrary text and corrupted valid lines never
    /// panic; an accepted move is finite.
    #[test]
    fn csr1_lines(
        text in "\\PC{0,80}",
        insertion in finite_mm(),
        rotation in finite_mm(),
        seq in any::<u32>(),
        at in any::<usize>(),
        with in any::<char>(),
        how in any::<u8>(),
    ) {
        let _ = csr1::Command::decode(&text);
        let _ = csr1::Report::decode(&text);
        let line = csr1::Command::Move { seq, insertion_mm: insertion, rotation_deg: rotation }.encode();
        prop_assert!(csr1::Command::decode(&line).is_ok(), "{}", line);
        if let Ok(csr1::Command::Move { insertion_mm, rotation_deg, .. }) =
            csr1::Command::decode(&corrupted(&line, at, with, how))
        {
            prop_assert!(insertion_mm.is_finite() && rotation_deg.is_finite());
        }
        let line = csr1::Report::Position {
            time_ms: u64::from(seq),
            insertion_mm: insertion,
            rotation_deg: rotation,
            flags: 0,
        }
        .encode();
        prop_assert!(csr1::Report::decode(&line).is_ok(), "{}", line);
        let _ = csr1::Report::decode(&corrupted(&line, at, with, how));
    }

    /// TMG1 (TorMag) and DCM1 (DC motor) lines, likewise.
    #[test]
    fn tmg1_and_dcm1_lines(
        text in "\\PC{0,80}",
        value in 0.0f64..500.0,
        seq in any::<u32>(),
        at in any::<usize>(),
        with in any::<char>(),
        how in any::<u8>(),
    ) {
        let _ = tmg1::Command::decode(&text);
        let _ = tmg1::Report::decode(&text);
        let _ = dcm1::Command::decode(&text);
        let _ = dcm1::Report::decode(&text);
        let line = tmg1::Command::Separation { seq, separation_mm: value }.encode();
        prop_assert!(tmg1::Command::decode(&line).is_ok(), "{}", line);
        if let Ok(tmg1::Command::Separation { separation_mm, .. }) =
            tmg1::Command::decode(&corrupted(&line, at, with, how))
        {
            prop_assert!(separation_mm.is_finite());
        }
        let line = dcm1::Command::Current { seq, current_ma: value }.encode();
        prop_assert!(dcm1::Command::decode(&line).is_ok(), "{}", line);
        if let Ok(dcm1::Command::Current { current_ma, .. }) =
            dcm1::Command::decode(&corrupted(&line, at, with, how))
        {
            prop_assert!(current_ma.is_finite());
        }
        let line = tmg1::Report::Status { time_ms: 5, separation_mm: value, torque_mnm: 3.0, flags: 0 }.encode();
        let _ = tmg1::Report::decode(&corrupted(&line, at, with, how));
        let line = dcm1::Report::Status { time_ms: 5, current_ma: value, roller_speed_rad_s: 1.0, flags: 0 }.encode();
        let _ = dcm1::Report::decode(&corrupted(&line, at, with, how));
    }

    /// Frames, truth, IMU and force-sensor CSV files: arbitrary text and
    /// corrupted valid files never panic; accepted frames are finite and in
    /// time order.
    #[test]
    fn recorded_files(text in "\\PC{0,200}", at in any::<usize>(), with in any::<char>(), how in any::<u8>()) {
        let _ = parse_frames("f", &text);
        let _ = parse_truth("f", &text);
        let _ = parse_imu("f", &text);
        let _ = csv::parse("f", &text);
        let valid = "{\"t\": 0.0, \"points\": [[0, 0, 0], [1, 0, 0], [2, 0.1, 0]], \"inserted_length\": 40}\n\
                     {\"t\": 0.033, \"points\": [[0, 0, 0], [1, 0, 0], [2, 0.2, 0]]}\n";
        prop_assert!(parse_frames("f", valid).is_ok());
        if let Ok(frames) = parse_frames("f", &corrupted(valid, at, with, how)) {
            for pair in frames.windows(2) {
                prop_assert!(pair[1].t_s > pair[0].t_s);
            }
            for frame in &frames {
                prop_assert!(frame.t_s.is_finite());
                prop_assert!(frame.points_mm.iter().flatten().all(|c| c.is_finite()));
            }
        }
    }

    /// The MiCarp calibration file: arbitrary text and corrupted valid
    /// files never panic; an accepted one has a rotation, a unit axis and a
    /// grasp threshold below the released voltage.
    #[test]
    fn micarp_calibration_files(text in "\\PC{0,200}", at in any::<usize>(), with in any::<char>(), how in any::<u8>()) {
        let _ = MicarpCalibration::from_json("m", &text);
        let (c, s) = (0.8, 0.6);
        let valid = format!(
            "{{\"r_1_from_2\": [[1, 0, 0], [0, {c}, -{s}], [0, {s}, {c}]], \"catheter_axis\": [1, 0, 0], \
             \"accel_offset1_g\": [0.01, 0, -0.02], \"accel_offset2_g\": [0, 0.01, 0], \
             \"gyro_bias1\": [0.001, 0, 0], \"gyro_bias2\": null, \"released_v\": 2.4, \
             \"grasp_threshold_v\": 1.2, \"alignment_rms_deg\": 0.8, \"samples_used\": 900}}"
        );
        prop_assert!(MicarpCalibration::from_json("m", &valid).is_ok());
        if let Ok(m) = MicarpCalibration::from_json("m", &corrupted(&valid, at, with, how)) {
            prop_assert!(m.grasp_threshold_v > 0.0 && m.grasp_threshold_v < m.released_v);
            let axis = m.catheter_axis;
            prop_assert!(((axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt() - 1.0).abs() < 1e-3);
        }
    }
}
