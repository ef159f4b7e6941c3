//! Telemetry logs (`.tlog`): every MAVLink frame behind an 8-byte big-endian
//! timestamp in microseconds since the Unix epoch — the format MAVProxy writes
//! and pymavlink's `mavlogdump.py` reads.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writing a telemetry log failed.
#[derive(Debug, thiserror::Error)]
pub enum TlogError {
    #[error("cannot create telemetry log {path}: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write telemetry log {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// One open `.tlog`, buffered; flushed by [`TlogWriter::flush`] and on drop.
#[derive(Debug)]
pub struct TlogWriter {
    path: PathBuf,
    out: BufWriter<File>,
    frames: u64,
}

impl TlogWriter {
    /// Creates (or truncates) the log at `path`.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, TlogError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| TlogError::Create {
            path: path.clone(),
            source,
        })?;
        Ok(Self {
            path,
            out: BufWriter::with_capacity(64 * 1024, file),
            frames: 0,
        })
    }

    /// The conventional name of vehicle `index`'s log (0-based index, 1-based
    /// name, as the vehicle's system id).
    pub fn vehicle_file_name(index: usize) -> String {
        format!("vehicle{}.tlog", index + 1)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Appends one frame with its timestamp.
    pub fn write_frame(&mut self, time_unix_us: u64, frame: &[u8]) -> Result<(), TlogError> {
        self.out
            .write_all(&time_unix_us.to_be_bytes())
            .and_then(|()| self.out.write_all(frame))
            .map_err(|source| TlogError::Write {
                path: self.path.clone(),
                source,
            })?;
        self.frames += 1;
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), TlogError> {
        self.out.flush().map_err(|source| TlogError::Write {
            path: self.path.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::frame::{FrameDecoder, encode_v2};
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::{MavMessage, SYSTEM_TIME_DATA};

    #[test]
    fn records_are_timestamp_then_frame() {
        let dir = std::env::temp_dir().join(format!("tlog-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(TlogWriter::vehicle_file_name(0));
        let msg = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: 1,
            time_boot_ms: 2,
        });
        let frame = encode_v2(MavHeader::default(), &msg);
        {
            let mut w = TlogWriter::create(&path).expect("create");
            w.write_frame(0x0102_0304_0506_0708, &frame).expect("write");
            w.write_frame(42, &frame).expect("write");
            assert_eq!(w.frames(), 2);
        }
        let bytes = std::fs::read(&path).expect("read back");
        assert!(path.ends_with("vehicle1.tlog"));
        assert_eq!(bytes.len(), 2 * (8 + frame.len()));
        assert_eq!(&bytes[..8], &[1, 2, 3, 4, 5, 6, 7, 8]);
        let second = 8 + frame.len();
        assert_eq!(
            u64::from_be_bytes(bytes[second..second + 8].try_into().unwrap()),
            42
        );
        let mut d = FrameDecoder::new();
        d.push(&bytes[8..8 + frame.len()]);
        assert_eq!(d.next_frame().map(|f| f.message), Some(msg));
        std::fs::remove_dir_all(&dir).ok();
    }
}
