//! Reading a rosbag2 recording (MCAP storage, rosbag2's default since ROS 2 Iron) one
//! chunk at a time: the summary's chunk indexes say which chunks hold the topics asked
//! for, so the other chunks are never read or decompressed, and memory holds one chunk
//! at a time whatever the bag's size.
use crate::error::{Error, Result};
use mcap::sans_io::indexed_reader::ReadOrder;
use mcap::sans_io::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
use mcap::sans_io::{SummaryReadEvent, SummaryReader};
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The command that converts a sqlite3 rosbag2 recording to MCAP storage.
pub const CONVERT_DB3: &str =
    "ros2 bag convert (ROS 2), or `pip install rosbags && rosbags-convert --src BAG \
     --dst OUT --dst-storage mcap`";

/// The `.mcap` files of a recording: a rosbag2 folder (its `metadata.yaml` beside them,
/// split files in name order) or one `.mcap` file.
pub fn mcap_files(bag: &Path) -> Result<Vec<PathBuf>> {
    let db3 = |p: &Path| {
        Error::data(
            p,
            format!("a sqlite3 rosbag2 recording; zlik reads MCAP storage. Convert it first: {CONVERT_DB3}"),
        )
    };
    if bag.is_file() {
        return match bag.extension().and_then(|e| e.to_str()) {
            Some("mcap") => Ok(vec![bag.to_path_buf()]),
            Some("db3") => Err(db3(bag)),
            _ => Err(Error::data(bag, "not a ROS 2 bag: expected a rosbag2 folder or a .mcap file")),
        };
    }
    let entries = std::fs::read_dir(bag).map_err(Error::io(bag, "cannot open the bag"))?;
    let mut files = vec![];
    for e in entries {
        let p = e.map_err(Error::io(bag, "cannot list the bag"))?.path();
        match p.extension().and_then(|e| e.to_str()) {
            Some("mcap") => files.push(p),
            Some("db3") => return Err(db3(&p)),
            _ => {}
        }
    }
    if files.is_empty() {
        let why = if bag.join("metadata.yaml").exists() {
            "its metadata.yaml names no .mcap file here"
        } else {
            "no metadata.yaml and no .mcap file"
        };
        return Err(Error::data(bag, format!("not a ROS 2 bag with MCAP storage: {why}")));
    }
    files.sort();
    Ok(files)
}

/// One channel of a bag: topic, ROS type (`nav_msgs/msg/Odometry`), message encoding.
#[derive(Clone, Debug)]
pub struct Topic {
    pub name: String,
    pub ros_type: String,
    pub encoding: String,
}

/// The summary (channels, schemas, chunk indexes) of one MCAP file.
pub fn summary(file: &mut std::fs::File, path: &Path) -> Result<mcap::Summary> {
    let mut reader = SummaryReader::new();
    let bad = |e: String| {
        Error::data(
            path,
            format!("cannot read the MCAP index ({e}); a recording cut short can be repaired with `mcap recover IN -o OUT`"),
        )
    };
    crate::data::mcap_guard::check_summary(file).map_err(bad)?;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| bad(e.to_string()))? {
            SummaryReadEvent::SeekRequest(pos) => {
                let at = file.seek(pos).map_err(|e| bad(e.to_string()))?;
                reader.notify_seeked(at);
            }
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(|e| bad(e.to_string()))?;
                reader.notify_read(n);
            }
        }
    }
    reader.finish().ok_or_else(|| bad("the file has no summary section".into()))
}

pub fn topics(s: &mcap::Summary) -> Vec<Topic> {
    let mut out: Vec<Topic> = s
        .channels
        .values()
        .map(|c| Topic {
            name: c.topic.clone(),
            ros_type: c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
            encoding: c.message_encoding.clone(),
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out.dedup_by(|a, b| a.name == b.name);
    out
}

/// What `for_each` hands each message to: (topic, log time ns, CDR bytes).
pub type OnMessage<'a> = dyn FnMut(&str, u64, &[u8]) -> Result<()> + 'a;

/// Every message on `wanted` topics of `path` (open as `file`, its summary `s`), in file
/// order: `f(topic, log_time, cdr)`. `read(bytes)` after each chunk, for a progress bar.
pub fn for_each(
    path: &Path,
    file: &mut std::fs::File,
    s: &mcap::Summary,
    wanted: &[&str],
    f: &mut OnMessage,
    read: &mut dyn FnMut(u64),
) -> Result<()> {
    // A chunk's sizes come from the index, before the chunk is read: a corrupt one must
    // not make us (or the reader, decompressing) reserve gigabytes (found by the fuzzer).
    let file_len = file.metadata().map(|m| m.len()).unwrap_or(u64::MAX);
    let max = crate::data::mcap_guard::MAX_RECORD;
    for c in &s.chunk_indexes {
        let end = c.chunk_start_offset.checked_add(c.chunk_length);
        if end.is_none_or(|e| e > file_len)
            || c.compressed_size > c.chunk_length
            || c.uncompressed_size > max as u64
        {
            return Err(Error::data(
                path,
                format!(
                    "the MCAP index lists a chunk at byte {} of {} bytes ({} uncompressed) in a file of \
                     {file_len} bytes (at most {max} uncompressed); the index is corrupt: `mcap recover \
                     IN -o OUT` rebuilds it",
                    c.chunk_start_offset, c.chunk_length, c.uncompressed_size
                ),
            ));
        }
    }
    let mut opts = IndexedReaderOptions::new()
        .with_order(ReadOrder::File)
        .include_topics(wanted.iter().map(|t| t.to_string()));
    opts.record_length_limit = Some(max);
    let mut reader = IndexedReader::new_with_options(s, opts)
        .map_err(|e| Error::data(path, format!("MCAP index: {e}")))?;
    let mut buf = vec![];
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| Error::data(path, format!("reading a chunk: {e}")))? {
            IndexedReadEvent::ReadChunkRequest { offset, length } => {
                buf.resize(length, 0);
                file.seek(SeekFrom::Start(offset)).and_then(|_| file.read_exact(&mut buf)).map_err(|e| {
                    Error::data(
                        path,
                        format!(
                            "chunk at byte {offset} is cut short ({e}); `mcap recover` may repair the file"
                        ),
                    )
                })?;
                read(length as u64);
                reader
                    .insert_chunk_record_data(offset, &buf)
                    .map_err(|e| Error::data(path, format!("chunk at byte {offset}: {e}")))?;
            }
            IndexedReadEvent::Message { header, data } => {
                let topic = s.channels.get(&header.channel_id).map(|c| c.topic.as_str()).unwrap_or("");
                f(topic, header.log_time, data)?;
            }
        }
    }
    Ok(())
}
