//! Exact CDR bytes, hand-computed from the ROS 2 (XCDR1, plain CDR) rules:
//! 4-byte encapsulation header `00 01 00 00` (CDR little endian), then the
//! body with every primitive aligned to its size relative to the start of
//! the body (u64/f64 to 8), sequences as a u32 length followed by the
//! (aligned) elements.

use mas_msgs::{
    cdr::{from_cdr_bytes, to_cdr_bytes, CdrError},
    AgentState, Clock, Control, ControllerState, Time,
};

const HDR: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

fn le_u32(v: u32) -> Vec<u8> {
    v.to_le_bytes().to_vec()
}
fn le_u64(v: u64) -> Vec<u8> {
    v.to_le_bytes().to_vec()
}
fn le_f64(v: f64) -> Vec<u8> {
    v.to_le_bytes().to_vec()
}
fn cat(parts: &[&[u8]]) -> Vec<u8> {
    parts.concat()
}

const STAMP: Time = Time::new(1, 2);

#[test]
fn time_and_clock() {
    let expected: Vec<u8> = vec![0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0];
    assert_eq!(to_cdr_bytes(&STAMP).unwrap(), expected);
    let clock = Clock { clock: STAMP };
    assert_eq!(to_cdr_bytes(&clock).unwrap(), expected);
    assert_eq!(from_cdr_bytes::<Clock>(&expected).unwrap(), clock);
    // Negative seconds are two's complement.
    let t = Time::new(-1, 5);
    assert_eq!(
        to_cdr_bytes(&t).unwrap(),
        vec![0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, 5, 0, 0, 0]
    );
}

#[test]
fn control_bytes() {
    let m = Control {
        stamp: STAMP,
        step: 3,
        agent: 4,
        u: 0.5,
    };
    #[rustfmt::skip]
    let expected: Vec<u8> = vec![
        0x00, 0x01, 0x00, 0x00,                         // CDR_LE, options
        0x01, 0x00, 0x00, 0x00,                         // 0: stamp.sec
        0x02, 0x00, 0x00, 0x00,                         // 4: stamp.nanosec
        0x03, 0, 0, 0, 0, 0, 0, 0,                      // 8: step (u64, 8-aligned)
        0x04, 0x00, 0x00, 0x00,                         // 16: agent
        0x00, 0x00, 0x00, 0x00,                         // 20: padding to 8
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0x3f, // 24: u = 0.5
    ];
    let bytes = to_cdr_bytes(&m).unwrap();
    assert_eq!(bytes, expected);
    assert_eq!(bytes.len(), 4 + 32);
    assert_eq!(from_cdr_bytes::<Control>(&bytes).unwrap(), m);
}

#[test]
fn agent_state_bytes() {
    let m = AgentState {
        stamp: STAMP,
        step: 3,
        agent: 4,
        x: vec![1.0, -2.0],
    };
    #[rustfmt::skip]
    let expected: Vec<u8> = vec![
        0x00, 0x01, 0x00, 0x00,
        0x01, 0x00, 0x00, 0x00,                         // 0: sec
        0x02, 0x00, 0x00, 0x00,                         // 4: nanosec
        0x03, 0, 0, 0, 0, 0, 0, 0,                      // 8: step
        0x04, 0x00, 0x00, 0x00,                         // 16: agent
        0x02, 0x00, 0x00, 0x00,                         // 20: x.len = 2 (already 8-aligned after)
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0x3f, // 24: 1.0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xc0, // 32: -2.0
    ];
    let bytes = to_cdr_bytes(&m).unwrap();
    assert_eq!(bytes, expected);
    assert_eq!(from_cdr_bytes::<AgentState>(&bytes).unwrap(), m);

    // Empty sequence: just the length, no padding after it.
    let empty = AgentState { x: vec![], ..m };
    let bytes = to_cdr_bytes(&empty).unwrap();
    assert_eq!(bytes.len(), 4 + 24);
    assert_eq!(&bytes[24..28], &[0, 0, 0, 0]);
    assert_eq!(from_cdr_bytes::<AgentState>(&bytes).unwrap(), empty);
}

#[test]
fn agent_state_with_padding_before_doubles() {
    // Body: 24 bytes up to and including x.len, then 8 per double.
    for n in 0..5usize {
        let m = AgentState {
            stamp: STAMP,
            step: 0,
            agent: 0,
            x: vec![0.25; n],
        };
        assert_eq!(to_cdr_bytes(&m).unwrap().len(), 4 + 24 + 8 * n);
    }
}

#[test]
fn controller_state_bytes() {
    let m = ControllerState {
        stamp: STAMP,
        step: 3,
        agent: 4,
        z: vec![1.0],
        alpha: vec![],
        zeta: vec![2.0],
        chi_hat: vec![],
        u: 0.5,
        active_links: vec![1, 2],
        dropped_links: vec![],
        deadline_misses: 7,
    };
    let expected = cat(&[
        &HDR,
        &le_u32(1),    // 0: sec
        &le_u32(2),    // 4: nanosec
        &le_u64(3),    // 8: step
        &le_u32(4),    // 16: agent
        &le_u32(1),    // 20: z.len
        &le_f64(1.0),  // 24: z[0]
        &le_u32(0),    // 32: alpha.len
        &le_u32(1),    // 36: zeta.len
        &le_f64(2.0),  // 40: zeta[0]
        &le_u32(0),    // 48: chi_hat.len
        &[0, 0, 0, 0], // 52: padding to 8 for u
        &le_f64(0.5),  // 56: u
        &le_u32(2),    // 64: active_links.len
        &le_u32(1),    // 68
        &le_u32(2),    // 72
        &le_u32(0),    // 76: dropped_links.len
        &le_u64(7),    // 80: deadline_misses
    ]);
    assert_eq!(expected.len(), 4 + 88);
    let bytes = to_cdr_bytes(&m).unwrap();
    assert_eq!(bytes, expected);
    assert_eq!(from_cdr_bytes::<ControllerState>(&bytes).unwrap(), m);

    // Padding inside: with alpha = [a], alpha's length is at 32 and its
    // double needs 4 bytes of padding (40); zeta's length then sits at 48
    // and its double again needs padding (56).
    let m2 = ControllerState {
        alpha: vec![3.0],
        ..m.clone()
    };
    let bytes = to_cdr_bytes(&m2).unwrap();
    let body = &bytes[4..];
    assert_eq!(&body[32..36], &le_u32(1)[..]); // alpha.len
    assert_eq!(&body[40..48], &le_f64(3.0)[..]); // alpha[0] after 4 bytes pad
    assert_eq!(&body[48..52], &le_u32(1)[..]); // zeta.len
    assert_eq!(&body[56..64], &le_f64(2.0)[..]); // zeta[0] after pad
    assert_eq!(from_cdr_bytes::<ControllerState>(&bytes).unwrap(), m2);
}

#[test]
fn big_endian_and_bad_payloads_decode_safely() {
    // Big endian Control, as a BE peer would send it.
    let mut be = vec![0x00, 0x00, 0x00, 0x00];
    be.extend(1i32.to_be_bytes());
    be.extend(2u32.to_be_bytes());
    be.extend(3u64.to_be_bytes());
    be.extend(4u32.to_be_bytes());
    be.extend([0, 0, 0, 0]);
    be.extend(0.5f64.to_be_bytes());
    let m: Control = from_cdr_bytes(&be).unwrap();
    assert_eq!(
        m,
        Control {
            stamp: STAMP,
            step: 3,
            agent: 4,
            u: 0.5
        }
    );

    assert_eq!(from_cdr_bytes::<Control>(&[0, 1]), Err(CdrError::TooShort(2)));
    assert!(matches!(
        from_cdr_bytes::<Control>(&[0x00, 0x03, 0, 0, 1, 2, 3, 4]),
        Err(CdrError::UnsupportedEncapsulation(_))
    ));
    // Truncated body.
    let good = to_cdr_bytes(&m).unwrap();
    for cut in 4..good.len() {
        assert!(from_cdr_bytes::<Control>(&good[..cut]).is_err(), "cut {cut}");
    }
    // A sequence length far larger than the payload must not allocate/panic.
    let mut evil = to_cdr_bytes(&AgentState::default()).unwrap();
    evil[24..28].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(from_cdr_bytes::<AgentState>(&evil).is_err());
}

#[test]
fn roundtrip_many() {
    for i in 0..50u32 {
        let f = i as f64;
        let s = AgentState {
            stamp: Time::from_secs_f64(f * 0.01).unwrap(),
            step: i as u64 * 1_000_003,
            agent: i,
            x: (0..i % 7).map(|k| f * k as f64 - 3.5).collect(),
        };
        assert_eq!(from_cdr_bytes::<AgentState>(&to_cdr_bytes(&s).unwrap()).unwrap(), s);
        let c = ControllerState {
            stamp: s.stamp,
            step: s.step,
            agent: i,
            z: s.x.clone(),
            alpha: vec![f; (i % 3) as usize],
            zeta: vec![-f; (i % 4) as usize],
            chi_hat: vec![f.sqrt(); (i % 5) as usize],
            u: -f,
            active_links: (0..i % 6).collect(),
            dropped_links: (0..i % 2).collect(),
            deadline_misses: u64::MAX - i as u64,
        };
        assert_eq!(
            from_cdr_bytes::<ControllerState>(&to_cdr_bytes(&c).unwrap()).unwrap(),
            c
        );
    }
}
