//! TensorBoard scalars of every iteration (`--tensorboard`), written without TensorFlow: one file
//! `RUN_DIR/tensorboard/events.out.tfevents.<unix time>.<host>` per session, of TFRecords around
//! `Event` protobufs, each iteration one event with every numeric metric of its metrics line at
//! step = `global_step`.
//!
//! A record is the data's length (u64, little-endian), the masked CRC32C of those 8 bytes (u32),
//! the data, and the data's masked CRC32C. The data is an `Event` (tensorflow/core/util/event.proto):
//! `double wall_time = 1; int64 step = 2;` and either `string file_version = 3` ("brain.Event:2",
//! the first event, which TensorBoard reads as the format's version) or `Summary summary = 5`,
//! with `repeated Value value = 1` and `Value { string tag = 1; float simple_value = 2; }`.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The folder of a run directory that holds the event files.
pub const DIR: &str = "tensorboard";

/// The version TensorBoard expects in the first event of a file.
const FILE_VERSION: &str = "brain.Event:2";

/// Appends events to one event file, flushed after each, so TensorBoard sees an iteration as
/// soon as it is written and a crash loses at most the event being written.
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

impl EventWriter {
    /// Creates `dir` if needed and a new event file in it, opened by its version event.
    pub fn create(dir: &Path) -> io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(format!(
            "events.out.tfevents.{}.{}",
            now().trunc() as u64,
            hostname()
        ));
        // Appending: a second session started within the same second (on the same host)
        // continues the file rather than truncating the first one's events.
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        let mut writer = Self {
            out: BufWriter::new(file),
            path,
        };
        let mut event = Vec::new();
        double_field(&mut event, 1, now());
        bytes_field(&mut event, 3, FILE_VERSION.as_bytes());
        writer.write_record(&event)?;
        Ok(writer)
    }

    /// Where the events go.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One event at `step` with a scalar per `(tag, value)`; values are stored as f32, as
    /// TensorBoard's scalars are.
    pub fn write_scalars<'a>(
        &mut self,
        step: u64,
        scalars: impl IntoIterator<Item = (&'a str, f64)>,
    ) -> io::Result<()> {
        let mut summary = Vec::new();
        for (tag, value) in scalars {
            let mut entry = Vec::new();
            bytes_field(&mut entry, 1, tag.as_bytes());
            float_field(&mut entry, 2, value as f32);
            bytes_field(&mut summary, 1, &entry);
        }
        let mut event = Vec::new();
        double_field(&mut event, 1, now());
        // int64 on the wire: a step beyond i64::MAX cannot occur (TOML caps total_steps there).
        varint_field(&mut event, 2, step);
        bytes_field(&mut event, 5, &summary);
        self.write_record(&event)
    }

    fn write_record(&mut self, data: &[u8]) -> io::Result<()> {
        let length = (data.len() as u64).to_le_bytes();
        self.out.write_all(&length)?;
        self.out.write_all(&masked_crc32c(&length).to_le_bytes())?;
        self.out.write_all(data)?;
        self.out.write_all(&masked_crc32c(data).to_le_bytes())?;
        self.out.flush()
    }
}

/// Seconds since the Unix epoch, as TensorBoard's wall times are.
fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The host name (gethostname(2)), for the file name (TensorFlow's convention); "localhost"
/// where there is none.
fn hostname() -> String {
    nix::unistd::gethostname()
        .ok()
        .map(|name| name.to_string_lossy().trim().replace(['/', '\\'], "_"))
        .filter(|name| !name.is_empty())
        .unwrap_or_else(|| "localhost".into())
}

/// Protobuf wire types.
const VARINT: u64 = 0;
const FIXED64: u64 = 1;
const LENGTH_DELIMITED: u64 = 2;
const FIXED32: u64 = 5;

fn varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8 & 0x7f) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn key(out: &mut Vec<u8>, field: u64, wire_type: u64) {
    varint(out, (field << 3) | wire_type);
}

fn varint_field(out: &mut Vec<u8>, field: u64, value: u64) {
    key(out, field, VARINT);
    varint(out, value);
}

fn double_field(out: &mut Vec<u8>, field: u64, value: f64) {
    key(out, field, FIXED64);
    out.extend_from_slice(&value.to_le_bytes());
}

fn float_field(out: &mut Vec<u8>, field: u64, value: f32) {
    key(out, field, FIXED32);
    out.extend_from_slice(&value.to_le_bytes());
}

fn bytes_field(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
    key(out, field, LENGTH_DELIMITED);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), TFRecord's checksum.
const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

fn crc32c(bytes: &[u8]) -> u32 {
    CRC32C.checksum(bytes)
}

/// TFRecord's masking, so a CRC stored inside CRC'd data does not checksum to a constant.
fn masked_crc32c(bytes: &[u8]) -> u32 {
    crc32c(bytes).rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::metric_names::{ENTROPY, EPISODIC_RETURN, GLOBAL_STEP};

    /// A field of a protobuf message as the reader below decodes it.
    #[derive(Debug, Clone, PartialEq)]
    enum Field {
        Varint(u64),
        Fixed64([u8; 8]),
        Bytes(Vec<u8>),
        Fixed32([u8; 4]),
    }

    fn read_varint(bytes: &mut &[u8]) -> u64 {
        let mut value = 0u64;
        for shift in (0..64).step_by(7) {
            let (&byte, rest) = bytes.split_first().expect("truncated varint");
            *bytes = rest;
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return value;
            }
        }
        panic!("varint longer than 10 bytes");
    }

    fn take(bytes: &mut &[u8], n: usize) -> Vec<u8> {
        let (head, rest) = bytes.split_at(n);
        *bytes = rest;
        head.to_vec()
    }

    /// An independent protobuf decoder: (field number, value) in order.
    fn fields(mut bytes: &[u8]) -> Vec<(u64, Field)> {
        let mut out = Vec::new();
        while !bytes.is_empty() {
            let key = read_varint(&mut bytes);
            let value = match key & 7 {
                0 => Field::Varint(read_varint(&mut bytes)),
                1 => Field::Fixed64(take(&mut bytes, 8).try_into().unwrap()),
                2 => {
                    let n = read_varint(&mut bytes) as usize;
                    Field::Bytes(take(&mut bytes, n))
                }
                5 => Field::Fixed32(take(&mut bytes, 4).try_into().unwrap()),
                other => panic!("wire type {other}"),
            };
            out.push((key >> 3, value));
        }
        out
    }

    /// An event decoded: wall time, step, file version, and the summary's (tag, value)s.
    #[derive(Debug, Default)]
    struct Event {
        wall_time: Option<f64>,
        step: u64,
        file_version: Option<String>,
        values: Vec<(String, f32)>,
    }

    fn event(data: &[u8]) -> Event {
        let mut event = Event::default();
        for (field, value) in fields(data) {
            match (field, value) {
                (1, Field::Fixed64(b)) => event.wall_time = Some(f64::from_le_bytes(b)),
                (2, Field::Varint(step)) => event.step = step,
                (3, Field::Bytes(v)) => event.file_version = Some(String::from_utf8(v).unwrap()),
                (5, Field::Bytes(summary)) => {
                    for (field, value) in fields(&summary) {
                        let (1, Field::Bytes(entry)) = (field, value) else {
                            panic!("summary field {field}");
                        };
                        let (mut tag, mut simple) = (None, None);
                        for (field, value) in fields(&entry) {
                            match (field, value) {
                                (1, Field::Bytes(t)) => tag = Some(String::from_utf8(t).unwrap()),
                                (2, Field::Fixed32(v)) => simple = Some(f32::from_le_bytes(v)),
                                other => panic!("value field {other:?}"),
                            }
                        }
                        event.values.push((tag.unwrap(), simple.unwrap()));
                    }
                }
                other => panic!("event field {other:?}"),
            }
        }
        event
    }

    /// The records of an event file, each CRC checked.
    fn records(mut bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while !bytes.is_empty() {
            let length: [u8; 8] = bytes[..8].try_into().unwrap();
            let length_crc = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
            assert_eq!(length_crc, masked_crc32c(&length), "length CRC");
            let n = u64::from_le_bytes(length) as usize;
            let data = &bytes[12..12 + n];
            let data_crc = u32::from_le_bytes(bytes[12 + n..16 + n].try_into().unwrap());
            assert_eq!(data_crc, masked_crc32c(data), "data CRC");
            out.push(data.to_vec());
            bytes = &bytes[16 + n..];
        }
        out
    }

    /// CRC-32C's check value (RFC 3720, B.4: "123456789", 32 zero bytes, 32 bytes 0xff, 32
    /// ascending bytes) and TFRecord's mask of it.
    #[test]
    fn crc32c_matches_the_standard() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c(&[0xffu8; 32]), 0x62A8_AB43);
        let ascending: Vec<u8> = (0..32).collect();
        assert_eq!(crc32c(&ascending), 0x46DD_794E);
        assert_eq!(crc32c(b""), 0);
        assert_eq!(
            masked_crc32c(b"123456789"),
            0xE306_9283u32.rotate_right(15).wrapping_add(0xa282_ead8)
        );
    }

    /// Invariant: what is written reads back: framing and both CRCs, the version event first,
    /// then one event per call with its step and every (tag, value), in order.
    #[test]
    fn events_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let before = now();
        let mut writer = EventWriter::create(&dir.path().join(DIR)).unwrap();
        let name = writer
            .path()
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .to_owned();
        assert!(name.starts_with("events.out.tfevents."), "{name}");
        writer
            .write_scalars(2048, [(EPISODIC_RETURN, -962.5), (ENTROPY, 1.25)])
            .unwrap();
        writer
            .write_scalars(300_000_000_000, [(GLOBAL_STEP, 4096.0)])
            .unwrap();
        let bytes = std::fs::read(writer.path()).unwrap();
        let events: Vec<Event> = records(&bytes).iter().map(|r| event(r)).collect();
        assert_eq!(events.len(), 3);
        assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
        for e in &events {
            let wall_time = e.wall_time.unwrap();
            assert!((before..before + 60.0).contains(&wall_time), "{wall_time}");
        }
        assert_eq!(events[1].step, 2048);
        assert_eq!(
            events[1].values,
            [
                (EPISODIC_RETURN.to_string(), -962.5),
                (ENTROPY.to_string(), 1.25)
            ]
        );
        assert_eq!(events[2].step, 300_000_000_000);
        assert_eq!(events[2].values, [(GLOBAL_STEP.to_string(), 4096.0)]);
    }

    /// A corrupted byte is caught by the reader's CRC check (so the round trip can fail).
    #[test]
    #[should_panic(expected = "data CRC")]
    fn a_corrupted_record_is_caught() {
        let dir = tempfile::tempdir().unwrap();
        let mut writer = EventWriter::create(dir.path()).unwrap();
        writer.write_scalars(1, [("a", 1.0)]).unwrap();
        let mut bytes = std::fs::read(writer.path()).unwrap();
        let last = bytes.len() - 6;
        bytes[last] ^= 1;
        records(&bytes);
    }
}
