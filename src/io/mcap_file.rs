//! Reading MCAP files: the summary (channels, schemas, statistics) and the
//! messages in `log_time` order, through the `mcap` crate's sans-I/O indexed
//! reader. Only the chunks that overlap the current time are held in memory,
//! so memory does not grow with the file; chunks may overlap in time and are
//! merged, whatever their order in the file. Files without a summary section
//! (unindexed, e.g. a recorder that crashed) are refused with a clear error.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::sans_io::{IndexedReadEvent, IndexedReader, SummaryReadEvent, SummaryReader};

use super::InputError;

/// One channel of a file, with its schema.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// `cdr`, `json`, ...
    pub message_encoding: String,
    /// e.g. `sensor_msgs/msg/Imu`; empty without a schema.
    pub schema_name: String,
    /// `ros2msg`, `jsonschema`, ...
    pub schema_encoding: String,
    /// Message count from the file's statistics, if it has them.
    pub message_count: Option<u64>,
}

/// One message, owned.
#[derive(Clone, Debug, PartialEq)]
pub struct RawMessage {
    pub channel_id: u16,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Vec<u8>,
}

/// An open MCAP file and its summary.
pub struct McapFile {
    path: PathBuf,
    file: File,
    summary: mcap::Summary,
}

impl McapFile {
    /// Opens `path` and reads its summary section.
    pub fn open(path: &Path) -> Result<Self, InputError> {
        let err = |e: mcap::McapError| InputError::Mcap {
            path: path.into(),
            message: format!("cannot read the summary at the end of the file (truncated or damaged?): {e}"),
        };
        let io_err = |source| InputError::Read { path: path.into(), source };
        let mut file = File::open(path).map_err(io_err)?;
        let mut magic = [0u8; 8];
        let n = file.read(&mut magic).map_err(io_err)?;
        if n < 8 || &magic != b"\x89MCAP0\r\n" {
            return Err(InputError::Mcap {
                path: path.into(),
                message: "not an MCAP file (no MCAP magic at the start)".into(),
            });
        }
        let size = file.metadata().map_err(io_err)?.len();
        let mut reader =
            SummaryReader::new_with_options(mcap::sans_io::SummaryReaderOptions::default().with_file_size(size));
        while let Some(event) = reader.next_event() {
            match event.map_err(err)? {
                SummaryReadEvent::SeekRequest(pos) => reader.notify_seeked(file.seek(pos).map_err(io_err)?),
                SummaryReadEvent::ReadRequest(n) => {
                    let read = file.read(reader.insert(n)).map_err(io_err)?;
                    reader.notify_read(read);
                }
            }
        }
        let summary = reader.finish().ok_or_else(|| InputError::Mcap {
            path: path.into(),
            message: "the file has no summary section (unindexed or truncated); re-index it with `mcap recover`".into(),
        })?;
        Ok(Self { path: path.into(), file, summary })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Channels sorted by id.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        let counts = self.summary.stats.as_ref().map(|s| &s.channel_message_counts);
        let mut out: Vec<ChannelInfo> = self
            .summary
            .channels
            .values()
            .map(|c| ChannelInfo {
                id: c.id,
                topic: c.topic.clone(),
                message_encoding: c.message_encoding.clone(),
                schema_name: c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
                message_count: counts.map(|m| m.get(&c.id).copied().unwrap_or(0)),
            })
            .collect();
        out.sort_by_key(|c| c.id);
        out
    }

    /// The key-value pairs of the first metadata record called `name`.
    pub fn metadata(&mut self, name: &str) -> Result<Option<std::collections::BTreeMap<String, String>>, InputError> {
        let Some(index) = self.summary.metadata_indexes.iter().find(|m| m.name == name).cloned() else {
            return Ok(None);
        };
        let size = self.file.metadata().map_err(|source| InputError::Read { path: self.path.clone(), source })?.len();
        if index.offset.saturating_add(index.length) > size {
            return Err(InputError::Mcap {
                path: self.path.clone(),
                message: format!("metadata record {name:?} points past the end of the file"),
            });
        }
        let mut buf = vec![0u8; index.length as usize];
        let f = &mut self.file;
        f.seek(SeekFrom::Start(index.offset))
            .and_then(|_| f.read_exact(&mut buf))
            .map_err(|source| InputError::Read { path: self.path.clone(), source })?;
        let local = mcap::records::MetadataIndex { offset: 0, ..index };
        let record = mcap::read::metadata(&buf, &local).map_err(|e| InputError::Mcap {
            path: self.path.clone(),
            message: format!("metadata record {name:?}: {e}"),
        })?;
        Ok(Some(record.metadata))
    }

    /// All messages in `log_time` order. Every chunk's sizes are checked
    /// against the file before anything is allocated, and its CRC (when the
    /// writer stored one) against its decompressed content.
    pub fn messages(&mut self) -> Result<Messages<'_>, InputError> {
        let fail = |message: String| InputError::Mcap { path: self.path.clone(), message };
        let expected = self.summary.stats.as_ref().map(|s| s.message_count);
        if self.summary.chunk_indexes.is_empty() && expected.is_some_and(|n| n > 0) {
            return Err(fail("the file's messages are not in chunks (unchunked MCAP), which semloc does not read; rewrite it with `mcap compress`".into()));
        }
        let size = self.file.metadata().map_err(|source| InputError::Read { path: self.path.clone(), source })?.len();
        for c in &self.summary.chunk_indexes {
            if c.chunk_start_offset.saturating_add(c.chunk_length) > size || c.compressed_size > size {
                return Err(fail(format!(
                    "chunk index at byte {} points past the end of the file ({size} bytes)",
                    c.chunk_start_offset
                )));
            }
            if c.uncompressed_size > MAX_CHUNK_BYTES {
                return Err(fail(format!(
                    "chunk at byte {} claims {} bytes uncompressed (limit {MAX_CHUNK_BYTES})",
                    c.chunk_start_offset, c.uncompressed_size
                )));
            }
            // (The mcap crate's reader panics on such a chunk: found by tests/e2e/fuzz.rs.)
            if c.compression.is_empty() && c.compressed_size != c.uncompressed_size {
                return Err(fail(format!(
                    "uncompressed chunk at byte {} has a stored size of {} bytes but claims {} uncompressed",
                    c.chunk_start_offset, c.compressed_size, c.uncompressed_size
                )));
            }
        }
        let options = mcap::sans_io::IndexedReaderOptions::new().with_record_length_limit(MAX_CHUNK_BYTES as usize);
        let reader = IndexedReader::new_with_options(&self.summary, options)
            .map_err(|e| fail(format!("cannot index chunks: {e}")))?;
        Ok(Messages { file: self, reader, buf: Vec::new(), failed: false, read: 0, expected })
    }

    /// Checks the CRC of the chunk whose compressed data starts at `offset`.
    fn check_chunk_crc(&mut self, offset: u64, compressed: &[u8]) -> Result<(), String> {
        let Some(index) = self.summary.chunk_indexes.iter().find(|c| c.compressed_data_offset().ok() == Some(offset))
        else {
            return Ok(());
        };
        // Chunk record: opcode (1), length (8), start (8), end (8), uncompressed size (8), CRC (4), ...
        let mut crc = [0u8; 4];
        self.file
            .seek(SeekFrom::Start(index.chunk_start_offset + 33))
            .and_then(|_| self.file.read_exact(&mut crc))
            .map_err(|e| format!("cannot read the chunk header: {e}"))?;
        let stored = u32::from_le_bytes(crc);
        if stored == 0 {
            return Ok(()); // the writer did not compute one
        }
        let n = index.uncompressed_size as usize;
        let data = match index.compression.as_str() {
            "" => compressed.to_vec(),
            "zstd" => zstd::bulk::decompress(compressed, n).map_err(|e| format!("zstd: {e}"))?,
            "lz4" => {
                let mut out = Vec::with_capacity(n);
                lz4::Decoder::new(compressed)
                    .and_then(|mut d| d.read_to_end(&mut out))
                    .map_err(|e| format!("lz4: {e}"))?;
                out
            }
            other => return Err(format!("unknown compression {other:?}")),
        };
        let computed = crc32fast::hash(&data);
        if computed != stored {
            Err(format!("CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"))
        } else {
            Ok(())
        }
    }
}

/// Largest chunk (compressed or not) semloc will load: 1 GiB.
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Iterator over the messages of an [`McapFile`] in `log_time` order.
pub struct Messages<'a> {
    file: &'a mut McapFile,
    reader: IndexedReader,
    buf: Vec<u8>,
    failed: bool,
    read: u64,
    /// Message count from the statistics, checked at the end.
    expected: Option<u64>,
}

impl Iterator for Messages<'_> {
    type Item = Result<RawMessage, InputError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let path = self.file.path.clone();
        loop {
            let Some(event) = self.reader.next_event() else {
                // The end: every message the statistics announce must have been seen.
                if let Some(n) = self.expected.filter(|&n| n > self.read) {
                    self.failed = true;
                    let message = format!(
                        "read {} of the {n} messages the statistics announce (messages outside chunks are not read)",
                        self.read
                    );
                    return Some(Err(InputError::Mcap { path, message }));
                }
                return None;
            };
            let event = match event {
                Ok(e) => e,
                Err(e) => {
                    self.failed = true;
                    return Some(Err(InputError::Mcap { path, message: e.to_string() }));
                }
            };
            match event {
                IndexedReadEvent::ReadChunkRequest { offset, length } => {
                    self.buf.resize(length, 0);
                    let f = &mut self.file.file;
                    let read = f.seek(SeekFrom::Start(offset)).and_then(|_| f.read_exact(&mut self.buf));
                    if let Err(source) = read {
                        self.failed = true;
                        return Some(Err(InputError::Read { path, source }));
                    }
                    let buf = std::mem::take(&mut self.buf);
                    let crc = self.file.check_chunk_crc(offset, &buf);
                    self.buf = buf;
                    if let Err(e) = crc {
                        self.failed = true;
                        return Some(Err(InputError::Mcap { path, message: format!("chunk at byte {offset}: {e}") }));
                    }
                    if let Err(e) = self.reader.insert_chunk_record_data(offset, &self.buf) {
                        self.failed = true;
                        return Some(Err(InputError::Mcap { path, message: format!("chunk at byte {offset}: {e}") }));
                    }
                }
                IndexedReadEvent::Message { header, data } => {
                    self.read += 1;
                    return Some(Ok(RawMessage {
                        channel_id: header.channel_id,
                        log_time_ns: header.log_time,
                        publish_time_ns: header.publish_time,
                        data: data.to_vec(),
                    }));
                }
            }
        }
    }
}
