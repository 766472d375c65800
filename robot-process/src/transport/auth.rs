//! Only the process launched for robot i can command robot i.
//!
//! The launcher draws a 256-bit key per robot process from the kernel's
//! CSPRNG and hands it over the child's stdin (a pipe no other process can
//! read: not the command line or the environment, which any process of the
//! same user can read in /proc). The child makes itself non-dumpable, so
//! another process of the same user cannot ptrace it or read its memory.
//! Every command sample (a process's commands of one tick) carries a keyed
//! BLAKE3 tag of all the fields of all its commands; the sim checks it with
//! the key of the process that serves those robots. A process
//! the launcher did not start has no key: whatever it publishes on the
//! command service (it can open it: same user, same files) is rejected, and
//! a replayed command answers an old sequence number.

use shared_types::{CommandSample, CMD_ESTIMATOR, CMD_TERMS, COMMAND_ESTIMATOR_AT, COMMAND_TERMS_AT};

/// The bytes of a [`CommandSample`] its tag covers with the estimator
/// message ([`CMD_ESTIMATOR`]) and the law's terms ([`CMD_TERMS`]): all but
/// the tag, which is the last field. The first [`COMMAND_ESTIMATOR_AT`]
/// are tagged always, the message's and the terms' bytes (in that order,
/// up to [`COMMAND_TERMS_AT`] and from it) when flagged.
const TAGGED: usize = core::mem::offset_of!(CommandSample, mac);
const _: () = assert!(TAGGED + 16 == core::mem::size_of::<CommandSample>());
const _: () = assert!(COMMAND_ESTIMATOR_AT < COMMAND_TERMS_AT && COMMAND_TERMS_AT < TAGGED);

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
        if s.len() != 64 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(KeyError::Malformed);
        }
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|_| KeyError::Malformed)?;
        }
        Ok(Key(k))
    }

    /// Every field before the tag in declaration order, little endian, the
    /// estimator message only when [`CMD_ESTIMATOR`] is set and the law's
    /// terms only when [`CMD_TERMS`] is: on a little-endian host the
    /// sample's own bytes (its layout has no padding, which `bytemuck::Pod`
    /// checks when compiled), copied a run at a time instead of field by
    /// field (the field-by-field copy was 8 % of a robot process's CPU at
    /// 64 robots).
    fn put(c: &CommandSample, buf: &mut Vec<u8>) {
        if cfg!(target_endian = "little") {
            let b = bytemuck::bytes_of(c);
            // the message is the run's tail before the terms
            let head = if c.flags & CMD_ESTIMATOR != 0 {
                COMMAND_TERMS_AT
            } else {
                COMMAND_ESTIMATOR_AT
            };
            buf.extend_from_slice(&b[..head]);
            if c.flags & CMD_TERMS != 0 {
                buf.extend_from_slice(&b[COMMAND_TERMS_AT..TAGGED]);
            }
        } else {
            Self::put_fields(c, buf);
        }
    }

    /// [`Key::put`] field by field.
    fn put_fields(c: &CommandSample, buf: &mut Vec<u8>) {
        let f64s = |buf: &mut Vec<u8>, v: &[f64]| {
            for x in v {
                buf.extend_from_slice(&x.to_bits().to_le_bytes());
            }
        };
        buf.extend_from_slice(&c.seq.to_le_bytes());
        buf.extend_from_slice(&c.robot.to_le_bytes());
        buf.extend_from_slice(&c.flags.to_le_bytes());
        f64s(buf, &c.u);
        f64s(buf, &c.uo);
        f64s(buf, &[c.delta]);
        for w in [c.compute_ns, c.delivery_ns, c.state_tick, c.sent_ns] {
            buf.extend_from_slice(&w.to_le_bytes());
        }
        if c.flags & CMD_ESTIMATOR != 0 {
            let e = &c.estimator;
            f64s(buf, &[e.x, e.y1, e.w1, e.y2, e.w2]);
            buf.extend_from_slice(&e.degree.to_le_bytes());
            buf.extend_from_slice(&e.rounds.to_le_bytes());
        }
        if c.flags & CMD_TERMS != 0 {
            for v in [c.ud, c.ua, c.b, c.gravity] {
                f64s(buf, &v);
            }
            buf.extend_from_slice(&c.active.to_le_bytes());
            buf.extend_from_slice(&c.gyro_case.to_le_bytes());
        }
    }

    /// The tag of a batch: one keyed hash over all its commands (BLAKE3
    /// hashes the chunks of a long input in parallel, so one tag for a
    /// process's 64 commands costs a fraction of 64 tags). The commands'
    /// bytes are hashed with zeros up to [`padded_len`], and that hash
    /// again with the bytes' length (8 bytes, little endian), so that a
    /// batch and the same batch with an all-zero command added, which the
    /// padding would hold, do not share a tag. (The length in the first
    /// hash's input would make 64 commands with their terms, 16 KiB, 8
    /// bytes too long for one pass of 16 chunks.)
    ///
    /// A batch of one chunk or less (up to 9 commands without the
    /// estimator message or the terms) is not padded, and its bytes are
    /// hashed once, as they are: the keyed hash is a PRF on inputs of any
    /// length, and no batch is [`OUTER`] bytes long, the second hash's
    /// input, so the two kinds of tag never hash the same input and
    /// neither can stand for the other. (Until 2026-12-22 it
    /// was hashed twice too: one compression of three for one command,
    /// on both sides.)
    fn tag(&self, cmds: &[CommandSample], buf: &mut Vec<u8>) -> [u64; 2] {
        buf.clear();
        for c in cmds {
            Self::put(c, buf);
        }
        let len = buf.len();
        let h = if len <= CHUNK {
            blake3::keyed_hash(&self.0, buf)
        } else {
            buf.resize(padded_len(len), 0);
            let inner = blake3::keyed_hash(&self.0, buf);
            let mut outer = [0u8; OUTER];
            outer[..32].copy_from_slice(inner.as_bytes());
            outer[32..].copy_from_slice(&(len as u64).to_le_bytes());
            blake3::keyed_hash(&self.0, &outer)
        };
        let b = h.as_bytes();
        let word = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[8 * i..8 * i + 8]);
            u64::from_le_bytes(w)
        };
        [word(0), word(1)]
    }

    /// Tags the commands one sample carries (`buf` is scratch space, kept
    /// between calls so signing allocates nothing once it has grown).
    pub fn sign_all(&self, cmds: &mut [CommandSample], buf: &mut Vec<u8>) {
        let t = self.tag(cmds, buf);
        for c in cmds {
            c.mac = t;
        }
    }

    /// Whether a sample's commands carry the tag this key gives them, all of
    /// them the same (compared without an early exit).
    pub fn verify_all(&self, cmds: &[CommandSample], buf: &mut Vec<u8>) -> bool {
        let t = self.tag(cmds, buf);
        let mut diff = 0u64;
        for c in cmds {
            diff |= (t[0] ^ c.mac[0]) | (t[1] ^ c.mac[1]);
        }
        diff == 0 && !cmds.is_empty()
    }
}

/// BLAKE3's chunk, bytes.
const CHUNK: usize = 1024;
/// The second hash's input for a batch longer than a chunk: the first
/// hash and the batch's length, bytes. Shorter than any batch: one
/// command's bytes are at least [`COMMAND_ESTIMATOR_AT`].
const OUTER: usize = 40;
const _: () = assert!(OUTER < COMMAND_ESTIMATOR_AT);
/// The chunks BLAKE3 hashes at once on the widest SIMD it has (AVX-512).
const WIDE: usize = 16;

/// How long the tagged input is made, with zeros, from `len` bytes: one
/// chunk or less as it is; up to 16 chunks, the next power of two chunks;
/// beyond, the next multiple of 16 chunks. BLAKE3 hashes 16, 8, 4 chunks
/// at a time and any chunks left over one by one: a 64-command batch
/// (9.7 KB, 9.5 chunks) took 4.7 µs, padded to 16 chunks 2.3 µs (x86-64
/// with AVX-512; 1 024 commands: 20.0 and 19.2 µs).
fn padded_len(len: usize) -> usize {
    let chunks = len.div_ceil(CHUNK);
    if chunks <= 1 {
        len
    } else if chunks <= WIDE {
        chunks.next_power_of_two() * CHUNK
    } else {
        chunks.div_ceil(WIDE) * WIDE * CHUNK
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
            flags: CMD_ESTIMATOR,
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
            sent_ns: 9,
            estimator: shared_types::EstimatorMessage {
                x: 0.25,
                rounds: 7,
                ..Default::default()
            },
            mac: [0; 2],
        }
    }

    /// The bytes tagged are the fields in order, little endian, whichever
    /// way they are copied: every field set apart from the others, and the
    /// tag itself not among them.
    #[test]
    fn the_sample_bytes_tagged_are_its_fields_in_order() {
        let mut c = sample();
        let mut next = 1.5f64;
        let mut f = || {
            next += 1.0;
            next
        };
        for v in [&mut c.u, &mut c.ud, &mut c.ua, &mut c.b, &mut c.uo, &mut c.gravity] {
            *v = [f(), -f(), f()];
        }
        c.flags = 0x0102_0304;
        c.active = 0x0a0b_0c0d;
        c.gyro_case = 5;
        c.compute_ns = u64::MAX - 3;
        c.delivery_ns = 1 << 40;
        c.estimator = shared_types::EstimatorMessage {
            x: f(),
            y1: f(),
            w1: f(),
            y2: f(),
            w2: f(),
            degree: 11,
            rounds: 12,
        };
        c.mac = [u64::MAX; 2];
        let message = TAGGED - (COMMAND_TERMS_AT - COMMAND_ESTIMATOR_AT);
        for (flags, len) in [
            (CMD_ESTIMATOR | CMD_TERMS | 2, TAGGED),
            (CMD_ESTIMATOR | 2, COMMAND_TERMS_AT),
            (CMD_TERMS | 2, message),
            (2, COMMAND_ESTIMATOR_AT),
        ] {
            c.flags = flags;
            let (mut fast, mut fields) = (Vec::new(), Vec::new());
            Key::put(&c, &mut fast);
            Key::put_fields(&c, &mut fields);
            assert_eq!(fields.len(), len);
            assert_eq!(fast, fields);
        }
    }

    /// Without [`CMD_TERMS`] the tag leaves the terms out (the sim reads
    /// them as 0); with it, a changed term does not verify, and neither
    /// does the flag set or cleared after signing.
    #[test]
    fn the_terms_are_tagged_when_they_travel() {
        let k = Key::random().unwrap();
        let mut buf = Vec::new();
        let mut with = [sample()];
        with[0].flags |= CMD_TERMS;
        with[0].ud = [1.0, 2.0, 3.0];
        k.sign_all(&mut with, &mut buf);
        let mut changed = with;
        changed[0].ud[1] = 2.5;
        assert!(!k.verify_all(&changed, &mut buf), "a changed term");
        let mut dropped = with;
        dropped[0].flags &= !CMD_TERMS;
        assert!(!k.verify_all(&dropped, &mut buf), "the terms dropped");
        let mut without = [sample()];
        k.sign_all(&mut without, &mut buf);
        let mut scribbled = without;
        scribbled[0].gravity = [9.0; 3];
        scribbled[0].gyro_case = 3;
        assert!(k.verify_all(&scribbled, &mut buf), "untagged bytes");
        let decoded = crate::controller::codec::from_sample(&scribbled[0]);
        assert_eq!((decoded.gravity, decoded.gyro_case), (glam::DVec3::ZERO, None));
        let mut added = without;
        added[0].flags |= CMD_TERMS;
        assert!(!k.verify_all(&added, &mut buf), "terms claimed after signing");
    }

    /// Without [`CMD_ESTIMATOR`] the tag leaves the estimator message out
    /// (the sim reads it as 0); with it, a changed message does not verify,
    /// and neither does the flag set or cleared after signing. A command
    /// is flagged when any byte of its message is not 0.
    #[test]
    fn the_estimator_message_is_tagged_when_it_travels() {
        use crate::controller::codec::{from_sample, to_sample};
        use gyroswarm_law::Command;
        let k = Key::random().unwrap();
        let mut buf = Vec::new();
        let mut with = [sample()];
        k.sign_all(&mut with, &mut buf);
        let mut dropped = with;
        dropped[0].flags &= !CMD_ESTIMATOR;
        assert!(!k.verify_all(&dropped, &mut buf), "the message dropped");
        let mut without = [sample()];
        without[0].flags = 0;
        without[0].estimator = Default::default();
        k.sign_all(&mut without, &mut buf);
        let mut scribbled = without;
        scribbled[0].estimator.y1 = 4.0;
        scribbled[0].estimator.rounds = 3;
        assert!(k.verify_all(&scribbled, &mut buf), "untagged bytes");
        assert_eq!(from_sample(&scribbled[0]).estimator, Default::default());
        let mut added = scribbled;
        added[0].flags |= CMD_ESTIMATOR;
        assert!(!k.verify_all(&added, &mut buf), "a message claimed after signing");

        let mut c = Command::zero();
        assert_eq!(to_sample(1, 2, &c, 0, 0, 0).flags & CMD_ESTIMATOR, 0, "no message");
        let sets: [fn(&mut Command); 4] = [
            |c: &mut Command| c.estimator.x = -0.0,
            |c: &mut Command| c.estimator.w2 = 1e-300,
            |c: &mut Command| c.estimator.rounds = 1,
            |c: &mut Command| c.estimator.degree = 1,
        ];
        for set in sets {
            c.estimator = Default::default();
            set(&mut c);
            let s = to_sample(1, 2, &c, 0, 0, 0);
            assert_ne!(s.flags & CMD_ESTIMATOR, 0, "{:?}", c.estimator);
            let back = from_sample(&s).estimator;
            assert_eq!(bytemuck::bytes_of(&back), bytemuck::bytes_of(&c.estimator));
        }
    }

    #[test]
    fn a_tag_verifies_only_under_its_key_and_for_its_fields() {
        let k = Key::random().unwrap();
        let other = Key::random().unwrap();
        assert_ne!(k, other);
        let mut buf = Vec::new();
        let mut batch = [sample(), sample()];
        batch[1].robot = 4;
        k.sign_all(&mut batch, &mut buf);
        assert!(k.verify_all(&batch, &mut buf));
        assert!(!other.verify_all(&batch, &mut buf), "another process's key");
        let mut forged = batch;
        forged[1].u[0] = 5.0;
        assert!(!k.verify_all(&forged, &mut buf), "a changed input");
        let mut moved = batch;
        moved[0].robot = 5;
        assert!(!k.verify_all(&moved, &mut buf), "another robot");
        let mut backdated = batch;
        backdated[1].sent_ns -= 1;
        assert!(!k.verify_all(&backdated, &mut buf), "another send time");
        let mut gossip = batch;
        gossip[0].estimator.y2 = 0.5;
        assert!(!k.verify_all(&gossip, &mut buf), "a changed estimator message");
        let mut replay = batch;
        replay[0].seq = 10;
        assert!(!k.verify_all(&replay, &mut buf), "another tick");
        assert!(!k.verify_all(&batch[..1], &mut buf), "a part of the batch");
        let swapped = [batch[1], batch[0]];
        assert!(!k.verify_all(&swapped, &mut buf), "reordered");
        assert!(!k.verify_all(&[sample()], &mut buf), "no tag");
        assert!(!k.verify_all(&[], &mut buf), "nothing");
    }

    /// The padding is zeros up to a length that is a function of the
    /// batch's length, and the length is hashed too: a batch and the same
    /// batch with an all-zero command added (whose bytes the padding
    /// holds) do not share a tag.
    #[test]
    fn the_padding_cannot_stand_for_a_command() {
        for (len, want) in [
            (0, 0),
            (152, 152),
            (1024, 1024),
            (1025, 2048),
            (9728, 16384),
            (16384, 16384),
        ] {
            assert_eq!(padded_len(len), want, "{len}");
        }
        assert_eq!(padded_len(16385), 32768);
        assert_eq!(padded_len(155_648), 163_840);
        let k = Key::random().unwrap();
        let mut buf = Vec::new();
        // 30 commands without terms: 30 × 152 bytes, 5 chunks, made 8
        let mut batch: Vec<CommandSample> = (0..30).map(|_| sample()).collect();
        k.sign_all(&mut batch, &mut buf);
        assert_eq!(30 * COMMAND_TERMS_AT, 4560);
        assert_eq!(buf.len(), 8192);
        assert!(buf[4560..].iter().all(|&b| b == 0));
        // one more (an all-zero command) still fits in those 8 chunks
        let mut longer = batch.clone();
        let mut zero: CommandSample = bytemuck::Zeroable::zeroed();
        zero.mac = batch[0].mac;
        longer.push(zero);
        assert!(k.verify_all(&batch, &mut buf));
        assert!(!k.verify_all(&longer, &mut buf), "a zero command added");
    }

    /// A batch of one chunk or less is hashed once, as it is; a longer one
    /// padded, and that hash again with its length.
    #[test]
    fn a_batch_of_one_chunk_is_hashed_once_as_it_is() {
        let k = Key::random().unwrap();
        let words = |h: blake3::Hash| {
            let b = h.as_bytes();
            let w = |i: usize| u64::from_le_bytes(b[8 * i..8 * i + 8].try_into().unwrap());
            [w(0), w(1)]
        };
        let mut buf = Vec::new();
        for n in [1usize, 9, 10, 30] {
            let mut batch: Vec<CommandSample> = (0..n as u32)
                .map(|r| CommandSample {
                    flags: 0,
                    robot: r,
                    ..sample()
                })
                .collect();
            k.sign_all(&mut batch, &mut buf);
            let bytes: Vec<u8> = batch
                .iter()
                .flat_map(|c| bytemuck::bytes_of(c)[..COMMAND_ESTIMATOR_AT].to_vec())
                .collect();
            assert_eq!(bytes.len(), n * 104);
            let once = words(blake3::keyed_hash(&k.0, &bytes));
            let mut padded = bytes.clone();
            padded.resize(padded_len(bytes.len()), 0);
            let mut outer = blake3::keyed_hash(&k.0, &padded).as_bytes().to_vec();
            outer.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
            let twice = words(blake3::keyed_hash(&k.0, &outer));
            let want = if bytes.len() <= CHUNK { once } else { twice };
            assert_eq!(batch[0].mac, want, "{n} commands, {} bytes", bytes.len());
            assert!(k.verify_all(&batch, &mut buf), "{n} commands");
        }
    }

    #[test]
    fn keys_round_trip_through_hex() {
        let k = Key::random().unwrap();
        assert_eq!(Key::from_hex(&k.to_hex()).unwrap(), k);
        assert!(Key::from_hex("abc").is_err());
        assert!(Key::from_hex(&"zz".repeat(32)).is_err());
        assert!(Key::from_hex(&format!("+1{}", "0".repeat(62))).is_err());
    }
}
