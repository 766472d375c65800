//! Only the process launched for robot i can command robot i.
//!
//! The launcher draws a 256-bit key per robot process from the kernel's
//! CSPRNG and hands it over the child's stdin (a pipe no other process can
//! read: not the command line or the environment, which any process of the
//! same user can read in /proc). The child makes itself non-dumpable, so
//! another process of the same user cannot ptrace it or read its memory.
//! Every command carries a keyed BLAKE3 tag of all its fields; the sim
//! checks it with the key of the process that serves that robot. A process
//! the launcher did not start has no key: whatever it publishes on the
//! command service (it can open it: same user, same files) is rejected, and
//! a replayed command answers an old sequence number.

use shared_types::CommandSample;

/// A robot process's key.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; 32]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(…)")
    }
}

/// A key could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The kernel's random source failed.
    #[error("cannot draw a key: {0}")]
    Random(std::io::Error),
    /// The text is not 64 hex digits.
    #[error("a key is 64 hex digits")]
    Malformed,
}

impl Key {
    /// A fresh key from getrandom(2).
    pub fn random() -> Result<Key, KeyError> {
        let mut k = [0u8; 32];
        let mut filled = 0;
        while filled < k.len() {
            let n = rustix::rand::getrandom(&mut k[filled..], rustix::rand::GetRandomFlags::empty())
                .map_err(|e| KeyError::Random(e.into()))?;
            filled += n;
        }
        Ok(Key(k))
    }

    /// 64 lowercase hex digits.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Parses [`Key::to_hex`]'s form.
    pub fn from_hex(s: &str) -> Result<Key, KeyError> {
        let s = s.trim();
        if s.len() != 64 || !s.is_ascii() {
            return Err(KeyError::Malformed);
        }
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|_| KeyError::Malformed)?;
        }
        Ok(Key(k))
    }

    fn tag(&self, c: &CommandSample) -> [u64; 2] {
        // every field but the tag, in declaration order
        let mut buf = [0u8; 200];
        let mut at = 0;
        let mut put = |bytes: &[u8]| {
            buf[at..at + bytes.len()].copy_from_slice(bytes);
            at += bytes.len();
        };
        put(&c.seq.to_le_bytes());
        put(&c.robot.to_le_bytes());
        put(&c.flags.to_le_bytes());
        for v in [c.u, c.ud, c.ua, c.b, c.uo, c.gravity] {
            for x in v {
                put(&x.to_bits().to_le_bytes());
            }
        }
        put(&c.delta.to_bits().to_le_bytes());
        put(&c.compute_ns.to_le_bytes());
        put(&c.delivery_ns.to_le_bytes());
        put(&c.active.to_le_bytes());
        put(&c.gyro_case.to_le_bytes());
        put(&c.state_tick.to_le_bytes());
        let h = blake3::keyed_hash(&self.0, &buf);
        let b = h.as_bytes();
        let word = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[8 * i..8 * i + 8]);
            u64::from_le_bytes(w)
        };
        [word(0), word(1)]
    }

    /// Writes `c`'s tag.
    pub fn sign(&self, c: &mut CommandSample) {
        c.mac = self.tag(c);
    }

    /// Whether `c`'s tag is the one this key gives (compared without an
    /// early exit).
    pub fn verify(&self, c: &CommandSample) -> bool {
        let t = self.tag(c);
        ((t[0] ^ c.mac[0]) | (t[1] ^ c.mac[1])) == 0
    }
}

/// Makes this process non-dumpable: no ptrace attach and no /proc/self/mem
/// for other processes of the same user (Linux `PR_SET_DUMPABLE`).
pub fn protect_process() -> std::io::Result<()> {
    rustix::process::set_dumpable_behavior(rustix::process::DumpableBehavior::NotDumpable).map_err(Into::into)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> CommandSample {
        CommandSample {
            seq: 9,
            robot: 3,
            flags: 0,
            u: [0.1, -0.2, 0.3],
            ud: [0.0; 3],
            ua: [0.0; 3],
            b: [0.0; 3],
            uo: [0.0; 3],
            gravity: [0.0; 3],
            delta: 1.0,
            compute_ns: 5,
            delivery_ns: 6,
            active: 0,
            gyro_case: 0,
            state_tick: 8,
            mac: [0; 2],
        }
    }

    #[test]
    fn a_tag_verifies_only_under_its_key_and_for_its_fields() {
        let k = Key::random().unwrap();
        let other = Key::random().unwrap();
        assert_ne!(k, other);
        let mut c = sample();
        k.sign(&mut c);
        assert!(k.verify(&c));
        assert!(!other.verify(&c), "another process's key");
        let mut forged = c;
        forged.u[0] = 5.0;
        assert!(!k.verify(&forged), "a changed input");
        let mut moved = c;
        moved.robot = 4;
        assert!(!k.verify(&moved), "another robot");
        let mut replay = c;
        replay.seq = 10;
        assert!(!k.verify(&replay), "another tick");
        assert!(!k.verify(&sample()), "no tag");
    }

    #[test]
    fn keys_round_trip_through_hex() {
        let k = Key::random().unwrap();
        assert_eq!(Key::from_hex(&k.to_hex()).unwrap(), k);
        assert!(Key::from_hex("abc").is_err());
        assert!(Key::from_hex(&"zz".repeat(32)).is_err());
    }
}
