//! A pass over an MCAP file's records, inside chunks too, before the `mcap` crate parses
//! them: every length-prefixed field must fit in its record. The crate reserves a
//! string's declared length up front (up to 4 GiB for one corrupt `u32`), so without this
//! a flipped bit can abort the process on a small machine instead of naming the file.
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// One field of a record body (MCAP spec, "Records").
#[derive(Clone, Copy)]
enum Field {
    Fixed(usize),
    /// u32 length + UTF-8 bytes.
    Str,
    /// u32 length + bytes.
    Bytes32,
    /// u64 length + bytes.
    Bytes64,
    /// u32 byte length + (string, string) entries.
    StrMap,
    /// u32 byte length + fixed-size entries.
    FixedMap,
}

fn layout(opcode: u8) -> &'static [Field] {
    use Field::*;
    match opcode {
        0x01 => &[Str, Str],                                      // Header
        0x03 => &[Fixed(2), Str, Str, Bytes32],                   // Schema
        0x04 => &[Fixed(4), Str, Str, StrMap],                    // Channel
        0x07 => &[Fixed(2), FixedMap],                            // MessageIndex
        0x08 => &[Fixed(32), FixedMap, Fixed(8), Str, Fixed(16)], // ChunkIndex
        0x09 => &[Fixed(16), Str, Str, Bytes64, Fixed(4)],        // Attachment
        0x0A => &[Fixed(40), Str, Str],                           // AttachmentIndex
        0x0B => &[Fixed(8 + 2 + 16 + 16), FixedMap],              // Statistics
        0x0C => &[Str, StrMap],                                   // Metadata
        0x0D => &[Fixed(16), Str],                                // MetadataIndex
        _ => &[], // fixed-size records, messages (data = rest), unknown opcodes
    }
}

/// The declared length at `at` (u32 or u64), if that many bytes follow it in `body`.
fn span(body: &[u8], at: usize, wide: bool) -> Option<usize> {
    let w = if wide { 8 } else { 4 };
    let raw = body.get(at..at.checked_add(w)?)?;
    let n = if wide {
        u64::from_le_bytes(raw.try_into().ok()?)
    } else {
        u32::from_le_bytes(raw.try_into().ok()?) as u64
    };
    let end = (at + w).checked_add(usize::try_from(n).ok()?)?;
    (end <= body.len()).then_some(end)
}

fn check_body(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut at = 0usize;
    for &f in layout(opcode) {
        let bad =
            || format!("record 0x{opcode:02x}: a length field points past the record's {} bytes", body.len());
        at = match f {
            Field::Fixed(n) => at.checked_add(n).filter(|&e| e <= body.len()).ok_or_else(bad)?,
            Field::Str | Field::Bytes32 | Field::FixedMap => span(body, at, false).ok_or_else(bad)?,
            Field::Bytes64 => span(body, at, true).ok_or_else(bad)?,
            Field::StrMap => {
                let end = span(body, at, false).ok_or_else(bad)?;
                let mut e = at + 4;
                while e < end {
                    e = span(&body[..end], e, false)
                        .and_then(|k| span(&body[..end], k, false))
                        .ok_or_else(bad)?;
                }
                end
            }
        };
    }
    Ok(())
}

/// The largest record or (decompressed) chunk accepted: our writer's chunks are ~1 MiB;
/// this leaves room for other producers' large messages and bounds a corrupt size.
pub const MAX_RECORD: usize = 256 << 20;

/// Every message of `bytes`, in file order, read in one pass: each record's length
/// fields are checked before the crate parses it (chunks decompressed once, their CRCs
/// checked first); schemas and channels are linked with the crate's own rules. The
/// crate's errors (bad magic, truncation, CRC) are returned as they are.
pub fn messages(bytes: &[u8]) -> Result<Vec<mcap::Message<'static>>, String> {
    use mcap::records::Record;
    let mut channels = mcap::read::ChannelAccumulator::default();
    let mut out = Vec::new();
    let mut past_data_end = false;
    for_each_record(bytes, |opcode, body| {
        if past_data_end {
            return Ok(()); // the summary repeats schemas and channels
        }
        match mcap::parse_record(opcode, body).map_err(|e| e.to_string())?.into_owned() {
            Record::Schema { header, data } => {
                channels.add_schema(header, data).map_err(|e| e.to_string())?
            }
            Record::Channel(c) => channels.add_channel(c).map_err(|e| e.to_string())?,
            Record::Message { header, data } => {
                let channel = channels.get(header.channel_id).ok_or_else(|| {
                    format!("a message on channel {} that was never defined", header.channel_id)
                })?;
                out.push(mcap::Message {
                    channel,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data,
                });
            }
            Record::DataEnd(_) => past_data_end = true,
            _ => {}
        }
        Ok(())
    })?;
    Ok(out)
}

/// The summary section of an MCAP file (found through its footer) with every record's
/// length fields checked, before a reader that seeks there (the ROS 2 import) parses it.
/// A file without a summary passes: the reader then says so.
pub fn check_summary(file: &mut (impl std::io::Read + std::io::Seek)) -> Result<(), String> {
    use std::io::SeekFrom;
    // Footer: opcode 0x02, length 20, summary start, summary offset start, CRC; magic.
    const TAIL: u64 = 1 + 8 + 20 + 8;
    let io = |e: std::io::Error| e.to_string();
    let size = file.seek(SeekFrom::End(0)).map_err(io)?;
    if size < TAIL {
        return Ok(());
    }
    let mut footer = [0u8; TAIL as usize];
    file.seek(SeekFrom::Start(size - TAIL)).map_err(io)?;
    file.read_exact(&mut footer).map_err(io)?;
    let start = u64::from_le_bytes(footer[9..17].try_into().unwrap_or([0; 8]));
    if footer[0] != 0x02 || start == 0 || start >= size - TAIL {
        return Ok(());
    }
    let len = usize::try_from(size - TAIL - start).map_err(|e| e.to_string())?;
    if len > MAX_RECORD {
        return Err(format!("a summary section of {len} bytes, over {MAX_RECORD}"));
    }
    let mut section = vec![0u8; len];
    file.seek(SeekFrom::Start(start)).map_err(io)?;
    file.read_exact(&mut section).map_err(io)?;
    let mut at = 0usize;
    while at < section.len() {
        let head = section.get(at..at + 9).ok_or("a summary record cut short")?;
        let n = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
        let body = usize::try_from(n)
            .ok()
            .and_then(|n| section.get(at + 9..(at + 9).checked_add(n)?))
            .ok_or_else(|| format!("summary record 0x{:02x} is longer than the section", head[0]))?;
        check_body(head[0], body)?;
        at += 9 + body.len();
    }
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    Ok(())
}

/// Walks every record of `bytes` with its length fields checked.
fn for_each_record(bytes: &[u8], mut f: impl FnMut(u8, &[u8]) -> Result<(), String>) -> Result<(), String> {
    let opts = LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(MAX_RECORD);
    let mut reader = LinearReader::new_with_options(opts);
    let mut rest = bytes;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { data, opcode } => {
                check_body(opcode, data)?;
                f(opcode, data)?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_string_length_past_its_record_is_caught() {
        let mut header = Vec::new();
        header.extend(3u32.to_le_bytes());
        header.extend(b"ros");
        header.extend(0u32.to_le_bytes());
        assert!(check_body(0x01, &header).is_ok());
        header[..4].copy_from_slice(&0x7fff_0000u32.to_le_bytes());
        assert!(check_body(0x01, &header).unwrap_err().contains("past the record"));
        // A channel whose metadata map holds an entry running past the map.
        let mut ch = vec![1, 0, 1, 0];
        for s in ["/t", "json"] {
            ch.extend((s.len() as u32).to_le_bytes());
            ch.extend(s.as_bytes());
        }
        ch.extend(8u32.to_le_bytes());
        ch.extend(1u32.to_le_bytes());
        ch.push(b'k');
        ch.extend(99u32.to_le_bytes());
        assert!(check_body(0x04, &ch).is_err());
    }
}
