//! Only the process launched for robot i can command robot i.
//!
//! The launcher draws a 256-bit key per robot process from the kernel's
//! CSPRNG and hands it over the child's stdin (a pipe no other process can
//! read: not the command line or the environment, which any process of the
//! same user can read in /proc). The child makes itself non-dumpable, so
//! another process of the same user cannot ptrace it or read its memory.
//! Every command sample (a process's commands of one tick) carries in its
//! header a keyed BLAKE3 tag of its records (every byte of every command
//! it carries), its send time, its record length and its count; the sim
//! checks it with the key of the process that serves those robots. A process
//! the launcher did not start has no key: whatever it publishes on the
//! command service (it can open it: same user, same files) is rejected, and
//! a replayed command answers an old sequence number.

use shared_types::{CommandHeader, RECORD_CORE, RECORD_LENGTHS};

// A record is the in-memory bytes of a command's first fields; the tag is
// defined over those bytes as little-endian data.
#[cfg(not(target_endian = "little"))]
compile_error!("command records are the little-endian bytes of CommandSample: a big-endian host is not supported");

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

    /// The tag of a command sample: its `records` (the payload as sent,
    /// `h.count` records of `h.stride` bytes) with the header's send time,
    /// stride and count (`h.mac` is not read). One keyed hash over all the
    /// records (BLAKE3 hashes the chunks of a long input in parallel, so
    /// one tag for a process's 1 024 commands costs a fraction of 1 024
    /// tags). Longer than a chunk, the records are read where they lie
    /// when they need no padding or are longer than 16 chunks; a sample of
    /// 2 to 16 chunks is hashed from a padded copy, and one of a chunk or
    /// less from a copy with its trailer (`Key::hash_copy`: the copy
    /// costs less than it saves).
    ///
    /// Up to one chunk (records and the 16-byte trailer: up to 9 records of
    /// the core), the tag is the keyed hash of the records followed by the
    /// trailer (send time, stride, count; little endian). Longer, it is the
    /// keyed hash of the records with zeros up to `padded_len` (a whole
    /// pass of BLAKE3's widest SIMD), hashed again with the trailer. The
    /// keyed hash is a PRF on inputs of any length; the second hash's input
    /// is `OUTER` bytes, shorter than any short sample's that
    /// [`Key::verifies`] accepts (one record of a record's length and the
    /// trailer), so the two kinds of tag never hash the same input. The
    /// count and the stride are in the trailer, so the padding cannot stand
    /// for a record, nor the same bytes be read as records of another
    /// length.
    pub fn tag(&self, h: &CommandHeader, records: &[u8]) -> [u64; 2] {
        let mut trailer = [0u8; 16];
        trailer[..8].copy_from_slice(&h.sent_ns.to_le_bytes());
        trailer[8..12].copy_from_slice(&h.stride.to_le_bytes());
        trailer[12..].copy_from_slice(&h.count.to_le_bytes());
        let len = records.len();
        let hash = if len + trailer.len() <= ONE_RECORD {
            self.hash_copy::<ONE_RECORD>(records, &trailer, len + trailer.len())
        } else if len + trailer.len() <= CHUNK {
            self.hash_copy::<CHUNK>(records, &trailer, len + trailer.len())
        } else {
            let padded = padded_len(len);
            let inner = if padded == len {
                blake3::keyed_hash(&self.0, records)
            } else {
                match padded / CHUNK {
                    2 => self.hash_copy::<{ 2 * CHUNK }>(records, &[], padded),
                    4 => self.hash_copy::<{ 4 * CHUNK }>(records, &[], padded),
                    8 => self.hash_copy::<{ 8 * CHUNK }>(records, &[], padded),
                    16 => self.hash_copy::<{ 16 * CHUNK }>(records, &[], padded),
                    _ => {
                        let mut hasher = blake3::Hasher::new_keyed(&self.0);
                        hasher.update(records);
                        hasher.update(&ZEROS[..padded - len]);
                        hasher.finalize()
                    }
                }
            };
            let mut outer = [0u8; OUTER];
            outer[..32].copy_from_slice(inner.as_bytes());
            outer[32..].copy_from_slice(&trailer);
            blake3::keyed_hash(&self.0, &outer)
        };
        let b = hash.as_bytes();
        let word = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[8 * i..8 * i + 8]);
            u64::from_le_bytes(w)
        };
        [word(0), word(1)]
    }

    /// The keyed hash of the first `hashed` bytes (at most `N`) of
    /// `records`, `trailer` and zeros after them, from a copy on the stack
    /// (a buffer of `N` bytes is zeroed first, so a small input gets a
    /// small one). Two uses: a short sample (the records and the trailer:
    /// the streaming hasher's set-up cost more than the copy, 1 374
    /// instructions a robot-tick against 1 181 at one robot a process,
    /// callgrind), and the records padded to 2 to 16 chunks (no trailer),
    /// which in one call the hasher takes in its widest pass, while the
    /// records and the zeros as two updates left the chunks around their
    /// seam to narrower passes (two and one chunk at a time where the seam
    /// is inside a chunk): a 64-record sample of the core (6 144 bytes, 8
    /// chunks padded) took 8.2 µs as two updates and 5.7 µs with the copy;
    /// 16 records 3.2 and 2.2 µs (AMD EPYC, Zen 1, AVX2; docs/performance.md, "One
    /// update for a padded tag").
    fn hash_copy<const N: usize>(&self, records: &[u8], trailer: &[u8], hashed: usize) -> blake3::Hash {
        let len = records.len();
        let mut one = [0u8; N];
        one[..len].copy_from_slice(records);
        one[len..len + trailer.len()].copy_from_slice(trailer);
        blake3::keyed_hash(&self.0, &one[..hashed])
    }

    /// Tags a command sample: `h.mac` from [`Key::tag`].
    pub fn seal(&self, h: &mut CommandHeader, records: &[u8]) {
        h.mac = self.tag(h, records);
    }

    /// Whether a command sample carries the tag this key gives it, and
    /// holds what its header says: at least one record, `count` of
    /// `stride` bytes, `stride` a record's length (the tag compared
    /// without an early exit).
    pub fn verifies(&self, h: &CommandHeader, records: &[u8]) -> bool {
        let t = self.tag(h, records);
        let diff = (t[0] ^ h.mac[0]) | (t[1] ^ h.mac[1]);
        diff == 0
            && h.count > 0
            && RECORD_LENGTHS.contains(&(h.stride as usize))
            && records.len() as u64 == u64::from(h.count) * u64::from(h.stride)
    }
}

/// BLAKE3's chunk, bytes.
const CHUNK: usize = 1024;
/// Room for one record of the core and the trailer, bytes.
const ONE_RECORD: usize = 128;
const _: () = assert!(RECORD_CORE + 16 <= ONE_RECORD);
/// The second hash's input for a sample longer than a chunk: the first
/// hash and the trailer (send time, stride, count), bytes. Shorter than any
/// short sample's input: one record and the trailer.
const OUTER: usize = 48;
const _: () = assert!(OUTER < RECORD_CORE + 16);
/// The chunks BLAKE3 hashes at once on the widest SIMD it has (AVX-512).
const WIDE: usize = 16;
/// The padding's zeros: less than [`WIDE`] chunks.
static ZEROS: [u8; WIDE * CHUNK] = [0; WIDE * CHUNK];

/// How long the tagged input is made, with zeros, from `len` bytes: one
/// chunk or less as it is; up to 16 chunks, the next power of two chunks;
/// beyond, the next multiple of 16 chunks. BLAKE3 hashes 16, 8, 4 or 2
/// chunks at a time and a chunk left over alone: a 64-command batch
/// (9.7 KB, 9.5 chunks) took 4.7 µs, padded to 16 chunks 2.3 µs (x86-64
/// with AVX-512; 1 024 commands: 20.0 and 19.2 µs). Always less than
/// [`WIDE`] chunks of zeros.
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
    use crate::controller::codec::{from_record, record};
    use crate::controller::group::{CommandSink, Records};
    use shared_types::{CommandSample, CMD_ESTIMATOR, CMD_TERMS, RECORD_ESTIMATOR, RECORD_FULL};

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
            sent_ns: 0,
            estimator: shared_types::EstimatorMessage {
                x: 0.25,
                rounds: 7,
                ..Default::default()
            },
        }
    }

    /// A sample's records and header, tagged under `k` (as a robot
    /// process's [`Records`] makes them).
    fn sealed(k: &Key, cmds: &[CommandSample], stride: usize, sent_ns: u64) -> (CommandHeader, Vec<u8>) {
        let mut r = Records::new(stride, cmds.len());
        cmds.iter().for_each(|c| r.push(*c));
        r.seal(sent_ns, Some(k));
        (*r.header(), r.records().to_vec())
    }

    /// Every byte of a record is tagged: a change anywhere in it, in the
    /// header's send time, stride or count, or another key, does not
    /// verify.
    #[test]
    fn a_tag_verifies_only_under_its_key_and_for_its_bytes() {
        let k = Key::random().unwrap();
        let other = Key::random().unwrap();
        assert_ne!(k, other);
        for stride in [RECORD_CORE, RECORD_ESTIMATOR, RECORD_FULL] {
            let mut batch = [sample(), sample()];
            batch[1].robot = 4;
            let (h, records) = sealed(&k, &batch, stride, 77);
            assert!(k.verifies(&h, &records), "stride {stride}");
            assert!(!other.verifies(&h, &records), "another process's key");
            for at in 0..records.len() {
                let mut changed = records.clone();
                changed[at] ^= 1;
                assert!(!k.verifies(&h, &changed), "stride {stride}: byte {at} changed");
            }
            let backdated = CommandHeader { sent_ns: 76, ..h };
            assert!(!k.verifies(&backdated, &records), "another send time");
            let fewer = CommandHeader { count: 1, ..h };
            assert!(!k.verifies(&fewer, &records[..stride]), "a part of the sample");
            let swapped: Vec<u8> = [&records[stride..], &records[..stride]].concat();
            assert!(!k.verifies(&h, &swapped), "reordered");
            assert!(!k.verifies(&CommandHeader { mac: [0; 2], ..h }, &records), "no tag");
        }
        // the same bytes read as records of another length: 3 × 96 = 2 × 144
        let batch = [sample(), sample(), sample()];
        let (h, records) = sealed(&k, &batch, RECORD_CORE, 1);
        assert_eq!(records.len(), 2 * RECORD_ESTIMATOR);
        let regrouped = CommandHeader {
            stride: RECORD_ESTIMATOR as u32,
            count: 2,
            ..h
        };
        assert!(!k.verifies(&regrouped, &records), "another stride");
        // a stride that is no record's length does not verify, tag or not
        let odd = CommandHeader {
            stride: 32,
            count: 9,
            ..h
        };
        assert!(
            !k.verifies(
                &CommandHeader {
                    mac: k.tag(&odd, &records),
                    ..odd
                },
                &records
            ),
            "stride 32"
        );
        let empty = CommandHeader {
            count: 0,
            stride: RECORD_CORE as u32,
            ..Default::default()
        };
        let empty = CommandHeader {
            mac: k.tag(&empty, &[]),
            ..empty
        };
        assert!(!k.verifies(&empty, &[]), "nothing");
    }

    /// A record shorter than the terms (or the message) carries none: the
    /// flag read back without them is cleared, and the bytes read as 0.
    #[test]
    fn a_record_carries_what_its_length_holds() {
        let mut c = sample();
        c.flags |= CMD_TERMS;
        c.ud = [1.0, 2.0, 3.0];
        c.gyro_case = 3;
        let full = from_record(record(&c, RECORD_FULL), 5);
        assert_eq!(full, CommandSample { sent_ns: 5, ..c });
        let with_message = from_record(record(&c, RECORD_ESTIMATOR), 5);
        assert_eq!(with_message.flags, CMD_ESTIMATOR);
        assert_eq!((with_message.ud, with_message.gyro_case), ([0.0; 3], 0));
        assert_eq!(with_message.estimator, c.estimator);
        let core = from_record(record(&c, RECORD_CORE), 5);
        assert_eq!(core.flags, 0);
        assert_eq!(core.estimator, Default::default());
        assert_eq!(
            (core.u, core.seq, core.robot, core.state_tick),
            (c.u, c.seq, c.robot, c.state_tick)
        );
    }

    /// The padding is zeros up to a length that is a function of the
    /// sample's length, and the count is hashed too: a sample and the same
    /// sample with an all-zero record added (whose bytes the padding holds)
    /// do not share a tag.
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
        for len in (0..200_000).step_by(997) {
            assert!(padded_len(len) - len < ZEROS.len(), "{len}");
        }
        let k = Key::random().unwrap();
        // 30 records of the core: 2 880 bytes, 3 chunks, made 4
        let batch: Vec<CommandSample> = (0..30).map(|_| sample()).collect();
        let (h, records) = sealed(&k, &batch, RECORD_CORE, 3);
        assert!(k.verifies(&h, &records));
        let mut longer = records.clone();
        longer.resize(records.len() + RECORD_CORE, 0);
        let added = CommandHeader { count: 31, ..h };
        assert!(!k.verifies(&added, &longer), "a zero record added");
        assert!(!k.verifies(&h, &longer), "a zero record added, the count kept");
    }

    /// The tag, recomputed from its definition: one hash of the records
    /// and the trailer up to one chunk; beyond, the padded records hashed,
    /// and that hash again with the trailer.
    #[test]
    fn the_tag_is_as_documented() {
        let k = Key::random().unwrap();
        let words = |h: blake3::Hash| {
            let b = h.as_bytes();
            let w = |i: usize| u64::from_le_bytes(b[8 * i..8 * i + 8].try_into().unwrap());
            [w(0), w(1)]
        };
        for (n, stride) in [
            (1usize, RECORD_CORE),
            (10, RECORD_CORE),
            (11, RECORD_CORE),
            (6, RECORD_ESTIMATOR),
            (7, RECORD_ESTIMATOR),
            (64, RECORD_FULL),
            (16, RECORD_CORE),
            (30, RECORD_CORE),
            (64, RECORD_CORE),
            (100, RECORD_CORE),
            (200, RECORD_CORE),
            (1024, RECORD_CORE),
        ] {
            let batch: Vec<CommandSample> = (0..n as u32).map(|r| CommandSample { robot: r, ..sample() }).collect();
            let (h, records) = sealed(&k, &batch, stride, 0x0102_0304_0506_0708);
            assert_eq!(records.len(), n * stride);
            let mut trailer = 0x0102_0304_0506_0708u64.to_le_bytes().to_vec();
            trailer.extend_from_slice(&(stride as u32).to_le_bytes());
            trailer.extend_from_slice(&(n as u32).to_le_bytes());
            let once = words(blake3::keyed_hash(&k.0, &[records.clone(), trailer.clone()].concat()));
            let mut padded = records.clone();
            padded.resize(padded_len(records.len()), 0);
            let mut outer = blake3::keyed_hash(&k.0, &padded).as_bytes().to_vec();
            outer.extend_from_slice(&trailer);
            let twice = words(blake3::keyed_hash(&k.0, &outer));
            let want = if records.len() + 16 <= CHUNK { once } else { twice };
            assert_eq!(h.mac, want, "{n} records of {stride} bytes");
        }
    }

    /// A command is flagged as carrying a message when any bit of it is
    /// not 0, and the message reads back as it was sent.
    #[test]
    fn a_message_is_flagged_when_any_bit_is_set() {
        use crate::controller::codec::{from_sample, to_sample};
        use gyroswarm_law::Command;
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
            let back = from_sample(&from_record(record(&s, RECORD_ESTIMATOR), 0)).estimator;
            assert_eq!(bytemuck::bytes_of(&back), bytemuck::bytes_of(&c.estimator));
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
