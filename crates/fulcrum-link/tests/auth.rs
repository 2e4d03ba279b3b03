//! Authentication of frames and the pairing secret.

use fulcrum_kinematics::se3::Se3;
use fulcrum_link::auth::{Key, NotAuthentic, OVERHEAD, pair};
use fulcrum_link::{Direction, Frame, MasterCommand, Receiver, Rejection};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

fn frame(seq: u64, time: f64) -> Frame {
    let c = MasterCommand {
        seq,
        time,
        servo_cp: Se3::identity(),
        grip: 0.5,
        engage: true,
        session: 1,
        request: None,
        clock_offset: 0.0,
        wave: None,
        hand_force: None,
        goal: None,
    };
    Frame::new(&c.encode()).unwrap()
}

fn dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("fulcrum-auth-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_sealed_frame_opens_only_intact_and_under_its_key() {
    let key = Key::from_bytes(&[7; 32]);
    let other = Key::from_bytes(&[8; 32]);
    let f = frame(1, 0.0);
    let sealed = key.seal(&f);
    assert_eq!(sealed.as_bytes().len(), f.as_bytes().len() + OVERHEAD);
    assert_eq!(key.open(sealed.as_bytes()), Ok(f));
    // Two seals of one frame differ (random nonces), both open.
    let again = key.seal(&f);
    assert_ne!(again.as_bytes(), sealed.as_bytes());
    assert_eq!(key.open(again.as_bytes()), Ok(f));
    assert_eq!(other.open(sealed.as_bytes()), Err(NotAuthentic));
    // Every single bit flipped anywhere is caught.
    for i in 0..sealed.as_bytes().len() {
        for bit in 0..8 {
            let mut b = sealed.as_bytes().to_vec();
            b[i] ^= 1 << bit;
            assert_eq!(key.open(&b), Err(NotAuthentic), "byte {i} bit {bit}");
        }
    }
    let b = sealed.as_bytes();
    assert_eq!(key.open(&b[..b.len() - 1]), Err(NotAuthentic));
    // A plain frame, however valid, is not a sealed one.
    assert_eq!(key.open(f.as_bytes()), Err(NotAuthentic));
}

#[test]
fn opening_never_panics_on_arbitrary_bytes() {
    let key = Key::from_bytes(&[1; 32]);
    let mut rng = Pcg64::seed_from_u64(3);
    for _ in 0..100_000 {
        let mut b: Vec<u8> = (0..rng.random_range(0..320)).map(|_| rng.random()).collect();
        if !b.is_empty() && rng.random_bool(0.5) {
            b[0] = 0xF2;
        }
        assert!(key.open(&b).is_err());
    }
}

#[test]
fn the_receiver_counts_forgeries_and_replays_and_acts_on_neither() {
    let key = Key::from_bytes(&[9; 32]);
    let attacker = Key::from_bytes(&[10; 32]);
    let mut r = Receiver::default();
    let s = key.seal(&frame(1, 0.0));
    assert!(r.accept_sealed(&key, s.as_bytes(), Direction::Command, 0.0, 0.1).is_ok());
    // Replayed as captured: authentic, and refused by its sequence number.
    assert_eq!(r.accept_sealed(&key, s.as_bytes(), Direction::Command, 0.001, 0.1), Err(Rejection::Replayed));
    // Forged under another key, with a sequence number far ahead that would roll the receiver.
    let forged = attacker.seal(&frame(u64::MAX, 0.002));
    assert_eq!(
        r.accept_sealed(&key, forged.as_bytes(), Direction::Command, 0.002, 0.1),
        Err(Rejection::Authentication)
    );
    assert_eq!(
        r.accept_sealed(&key, frame(2, 0.002).as_bytes(), Direction::Command, 0.002, 0.1),
        Err(Rejection::Authentication)
    );
    assert_eq!(r.last_seq, Some(1));
    assert!(r.accept_sealed(&key, key.seal(&frame(2, 0.003)).as_bytes(), Direction::Command, 0.003, 0.1).is_ok());
    assert_eq!((r.rejected.authentication, r.rejected.replayed, r.accepted), (2, 1, 2));
}

#[test]
fn a_pairing_secret_is_the_owners_only_and_is_refused_otherwise() {
    let d = dir("pair");
    let path = d.join("link.key");
    pair(&path).unwrap();
    let key = Key::load(&path).unwrap();
    let f = frame(1, 0.0);
    assert_eq!(key.open(key.seal(&f).as_bytes()), Ok(f));
    // A second pairing does not overwrite the first.
    assert!(pair(&path).unwrap_err().contains("link.key"));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Key::load(&path).unwrap_err();
        assert!(e.contains("link.key") && e.contains("644") && e.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    std::fs::write(&path, "not hex\n").unwrap();
    let e = Key::load(&path).unwrap_err();
    assert!(e.contains("64 hexadecimal digits"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}
