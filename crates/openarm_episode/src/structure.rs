//! A structural check of an MCAP file before the `mcap` crate parses it.
//!
//! `mcap` 0.26 trusts the length fields inside records: a string's `u32`
//! length is allocated before its bytes are read, a chunk's claimed
//! uncompressed size and the lengths of the records inside a chunk are
//! reserved before decompressing. A flipped bit in a 20 KB episode made it
//! ask for 400 petabytes and abort the process (found by the decoders'
//! fuzz harness, tests/fuzz). Every reader in this crate walks the file
//! with [`check`] first: each record's length fields must fit in the
//! record, each chunk's claimed size must be plausible, and each chunk is
//! decompressed here into a buffer of its claimed size and its records
//! walked the same way. Only then does `mcap` see the bytes.
//!
//! Record layouts: the MCAP specification,
//! <https://mcap.dev/spec> (opcodes 0x01–0x0F).

/// Where the first record that does not hold together starts, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Broken {
    /// Byte offset of the record in the file.
    pub offset: usize,
    /// What is wrong.
    pub reason: String,
}

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Walk the file's records. A record cut short by the end of the bytes
/// ends the walk without an error (a killed writer's file), and the
/// answer is where it ends: the readers give `mcap` only the bytes before
/// it (its streaming reader would start decompressing a cut chunk on the
/// sizes it claims).
pub(crate) fn check(bytes: &[u8]) -> Result<usize, Broken> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        // Refused here: mcap's linear readers check the start magic, but
        // its summary reader reads from the footer at the end whatever
        // the start holds (found by the 10^6-input run).
        return Err(Broken {
            offset: 0,
            reason: "not an MCAP file: it does not start with the MCAP magic".into(),
        });
    }
    let mut last_opcode = None;
    // Where records start, and the offsets the summary points at (mcap
    // parses a record wherever an index or the footer says one starts).
    let mut starts = Vec::new();
    let mut pointers: Vec<(u64, &'static str)> = Vec::new();
    let mut offset = MAGIC.len();
    while bytes.len() - offset >= 9 {
        let opcode = bytes[offset];
        let len = u64::from_le_bytes(bytes[offset + 1..offset + 9].try_into().unwrap_or([0; 8]));
        let available = (bytes.len() - offset - 9) as u64;
        if len > available {
            break;
        }
        let body = &bytes[offset + 9..offset + 9 + len as usize];
        starts.push(offset as u64);
        record(opcode, body, true, &mut pointers).map_err(|reason| Broken {
            offset,
            reason: format!("record at byte {offset} (opcode {opcode:#04x}): {reason}"),
        })?;
        offset += 9 + len as usize;
        // Not stopped at a footer: a footer opcode in the middle (a flipped
        // byte) would leave unwalked records that mcap's summary reader
        // parses. A whole file ends with its footer and the end magic,
        // which is too short to be taken for a record.
        last_opcode = Some(opcode);
    }
    let complete = last_opcode == Some(0x02) && offset + MAGIC.len() == bytes.len() && bytes.ends_with(MAGIC);
    let end = if complete { bytes.len() } else { offset };
    // The footer mcap reads: the 29 bytes before the end magic of what the
    // callers hand it, `bytes[..end]`. For a cut file that is the end of
    // the last whole record, and a record whose body ends with a footer
    // and the magic (spliced bytes) reads as one (found by the 10^6-input
    // run: mcap parsed a "summary" where that footer pointed, and asked
    // for 2 GB).
    const FOOTER_BYTES: usize = 9 + 20;
    let given = &bytes[..end];
    if given.len() >= MAGIC.len() * 2 + FOOTER_BYTES && given.ends_with(MAGIC) {
        let footer_at = given.len() - MAGIC.len() - FOOTER_BYTES;
        let footer = &given[footer_at..given.len() - MAGIC.len()];
        if footer[0] == 0x02 {
            record(0x02, &footer[9..], true, &mut pointers).map_err(|reason| Broken {
                offset: footer_at,
                reason: format!("the footer: {reason}"),
            })?;
        }
    }
    for (at, what) in pointers {
        if at != 0 && starts.binary_search(&at).is_err() {
            // The first record that points astray, or the end of what was walked.
            let offset = usize::try_from(at).unwrap_or(usize::MAX).min(offset);
            return Err(Broken {
                offset: starts.iter().rev().find(|&&s| s < at).map_or(offset, |&s| s as usize),
                reason: format!("{what} points at byte {at}, where no record starts"),
            });
        }
    }
    Ok(end)
}

/// Walk a run of whole records that starts at byte 0 of `bytes` (a file's
/// summary section, read alone): each record's length fields must fit.
pub(crate) fn check_records(bytes: &[u8]) -> Result<(), Broken> {
    let mut offset = 0;
    let mut pointers = Vec::new();
    while offset < bytes.len() {
        if bytes.len() - offset < 9 {
            return Err(Broken {
                offset,
                reason: format!("a record cut short at byte {offset} of the summary"),
            });
        }
        let opcode = bytes[offset];
        let len = u64::from_le_bytes(bytes[offset + 1..offset + 9].try_into().unwrap_or([0; 8]));
        let available = (bytes.len() - offset - 9) as u64;
        if len > available {
            return Err(Broken {
                offset,
                reason: format!("a summary record claims {len} bytes where {available} are left"),
            });
        }
        let body = &bytes[offset + 9..offset + 9 + len as usize];
        record(opcode, body, true, &mut pointers).map_err(|reason| Broken {
            offset,
            reason: format!("summary record at byte {offset} (opcode {opcode:#04x}): {reason}"),
        })?;
        offset += 9 + len as usize;
    }
    Ok(())
}

/// One record's body, checked as [`check`] checks it (`opcode` its type).
pub(crate) fn check_record(opcode: u8, body: &[u8]) -> Result<(), String> {
    record(opcode, body, true, &mut Vec::new())
}

/// A cursor over a record's body that refuses lengths beyond it.
struct Fields<'a> {
    rest: &'a [u8],
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        if n > self.rest.len() as u64 {
            return Err(format!("{what} claims {n} bytes where {} are left", self.rest.len()));
        }
        let (head, tail) = self.rest.split_at(n as usize);
        self.rest = tail;
        Ok(head)
    }
    fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
        self.take(n, what).map(|_| ())
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().map_err(|_| what.to_owned())?))
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().map_err(|_| what.to_owned())?))
    }
    /// A `u32`-length string (or byte array).
    fn string(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)?;
        self.take(u64::from(n), what)
    }
    /// A `u32`-byte-length map of strings to strings.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)?;
        let mut entries = Fields {
            rest: self.take(u64::from(n), what)?,
        };
        while !entries.rest.is_empty() {
            entries.string(what)?;
            entries.string(what)?;
        }
        Ok(())
    }
    /// A `u32`-byte-length array of fixed-size entries.
    fn fixed_array(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)?;
        self.skip(u64::from(n), what)
    }
}

fn record(opcode: u8, body: &[u8], top_level: bool, pointers: &mut Vec<(u64, &'static str)>) -> Result<(), String> {
    let mut f = Fields { rest: body };
    match opcode {
        // Header: profile, library.
        0x01 => {
            f.string("profile")?;
            f.string("library")?;
        }
        // Schema: id, name, encoding, data.
        0x03 => {
            f.skip(2, "schema id")?;
            f.string("schema name")?;
            f.string("schema encoding")?;
            f.string("schema data")?;
        }
        // Channel: id, schema id, topic, message encoding, metadata.
        0x04 => {
            f.skip(4, "channel ids")?;
            f.string("topic")?;
            f.string("message encoding")?;
            f.string_map("channel metadata")?;
        }
        // Chunk: times, sizes, CRC, compression, records.
        0x06 if top_level => {
            f.skip(16, "chunk times")?;
            let uncompressed_size = f.u64("uncompressed size")?;
            f.skip(4, "uncompressed CRC")?;
            let compression = f.string("compression")?;
            let compressed_size = f.u64("compressed size")?;
            let data = f.take(compressed_size, "chunk records")?;
            chunk(uncompressed_size, compression, data)?;
        }
        // Message index: channel, records.
        0x07 => {
            f.skip(2, "channel id")?;
            f.fixed_array("message index entries")?;
        }
        // Footer: summary start, summary offset start, CRC.
        0x02 => {
            pointers.push((f.u64("summary start")?, "the footer's summary start"));
            pointers.push((f.u64("summary offset start")?, "the footer's summary offset start"));
        }
        // Chunk index: times, offset, length, message index offsets,
        // message index length, compression, sizes.
        0x08 => {
            f.skip(16, "chunk times")?;
            pointers.push((f.u64("chunk start offset")?, "a chunk index"));
            f.skip(8, "chunk length")?;
            f.fixed_array("message index offsets")?;
            f.skip(8, "message index length")?;
            f.string("compression")?;
            f.skip(16, "chunk sizes")?;
        }
        // Attachment: times, name, media type, data, CRC.
        0x09 => {
            f.skip(16, "attachment times")?;
            f.string("attachment name")?;
            f.string("media type")?;
            let n = f.u64("attachment data")?;
            f.skip(n, "attachment data")?;
        }
        // Attachment index: offset, length, times, size, name, media type.
        0x0A => {
            pointers.push((f.u64("attachment offset")?, "an attachment index"));
            f.skip(32, "attachment index fields")?;
            f.string("attachment name")?;
            f.string("media type")?;
        }
        // Statistics: counts, times, channel message counts.
        0x0B => {
            f.skip(42, "statistics counts and times")?;
            f.fixed_array("channel message counts")?;
        }
        // Metadata: name, map.
        0x0C => {
            f.string("metadata name")?;
            f.string_map("metadata")?;
        }
        // Metadata index: offset, length, name.
        0x0D => {
            pointers.push((f.u64("metadata offset")?, "a metadata index"));
            f.skip(8, "metadata length")?;
            f.string("metadata name")?;
        }
        // Summary offset: group opcode, start, length.
        0x0E => {
            f.skip(1, "group opcode")?;
            pointers.push((f.u64("group start")?, "a summary offset"));
        }
        0x06 => return Err("a chunk inside a chunk".into()),
        // Footer, message, summary offset, data end: fixed fields and
        // trailing data only; unknown opcodes are skipped whole.
        _ => {}
    }
    Ok(())
}

/// The most a chunk may claim to hold uncompressed: LZ4 expands at most
/// about 255 times, and the recorder's chunks hold about a second.
const MAX_UNCOMPRESSED_BYTES: u64 = 1 << 30;

fn chunk(uncompressed_size: u64, compression: &[u8], data: &[u8]) -> Result<(), String> {
    use std::io::Read;
    let compressed_size = data.len() as u64;
    let bound = if compression.is_empty() {
        compressed_size
    } else {
        compressed_size.saturating_mul(256).saturating_add(64 * 1024)
    }
    .min(MAX_UNCOMPRESSED_BYTES);
    if uncompressed_size > bound {
        return Err(format!(
            "a chunk claims {uncompressed_size} bytes uncompressed from {compressed_size} bytes"
        ));
    }
    let claimed = uncompressed_size as usize;
    let mut buf = Vec::with_capacity(claimed);
    match compression {
        b"" => buf.extend_from_slice(data),
        b"lz4" => {
            let decoder = lz4::Decoder::new(data).map_err(|e| format!("the chunk does not decode (lz4: {e})"))?;
            decoder
                .take(uncompressed_size.saturating_add(1))
                .read_to_end(&mut buf)
                .map_err(|e| format!("the chunk does not decode (lz4: {e})"))?;
        }
        other => {
            return Err(format!(
                "compression `{}` is not one this recorder writes (lz4 or none)",
                String::from_utf8_lossy(other)
            ));
        }
    }
    if buf.len() != claimed {
        return Err(format!(
            "a chunk holds {} bytes uncompressed where it claims {claimed}",
            buf.len()
        ));
    }
    let mut rest = buf.as_slice();
    while !rest.is_empty() {
        if rest.len() < 9 {
            return Err("a record inside a chunk is cut short".into());
        }
        let opcode = rest[0];
        let len = u64::from_le_bytes(rest[1..9].try_into().unwrap_or([0; 8]));
        let left = (rest.len() - 9) as u64;
        if len > left {
            return Err(format!(
                "a record inside a chunk claims {len} bytes where {left} are left"
            ));
        }
        let mut ignored = Vec::new();
        record(opcode, &rest[9..9 + len as usize], false, &mut ignored).map_err(|e| format!("inside a chunk: {e}"))?;
        rest = &rest[9 + len as usize..];
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(records: &[(u8, Vec<u8>)]) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        for (op, body) in records {
            out.push(*op);
            out.extend_from_slice(&(body.len() as u64).to_le_bytes());
            out.extend_from_slice(body);
        }
        out
    }

    fn string(s: &[u8]) -> Vec<u8> {
        let mut out = (s.len() as u32).to_le_bytes().to_vec();
        out.extend_from_slice(s);
        out
    }

    #[test]
    fn lengths_beyond_their_record_are_refused_before_anything_is_allocated() {
        let good = [string(b"ros2msg"), string(b"openarm")].concat();
        // Not MCAP at all: mcap's summary reader would read from the end.
        assert_eq!(check(b"not an mcap file at all").unwrap_err().offset, 0);
        let whole = file(&[(0x01, good.clone())]);
        assert_eq!(check(&whole), Ok(whole.len()));
        let mut bad = good;
        bad[..4].copy_from_slice(&u32::MAX.to_le_bytes());
        let err = check(&file(&[(0x01, bad)])).unwrap_err();
        assert_eq!(err.offset, 8);
        assert!(err.reason.contains("profile claims 4294967295 bytes"), "{err:?}");
        // A chunk that claims a petabyte.
        let mut chunk = vec![0u8; 16];
        chunk.extend_from_slice(&(1u64 << 50).to_le_bytes());
        chunk.extend_from_slice(&[0; 4]);
        chunk.extend_from_slice(&string(b"lz4"));
        chunk.extend_from_slice(&4u64.to_le_bytes());
        chunk.extend_from_slice(&[1, 2, 3, 4]);
        let err = check(&file(&[(0x06, chunk)])).unwrap_err();
        assert!(
            err.reason.contains("claims 1125899906842624 bytes uncompressed"),
            "{err:?}"
        );
        // A footer opcode in the middle does not end the walk: the records
        // after it are checked too.
        let mut fake_footer = vec![0u8; 20];
        fake_footer[..8].copy_from_slice(&0u64.to_le_bytes());
        let mut bad_after = [string(b"x"), string(b"y")].concat();
        bad_after[..4].copy_from_slice(&u32::MAX.to_le_bytes());
        let err = check(&file(&[(0x02, fake_footer), (0x01, bad_after)])).unwrap_err();
        assert!(err.reason.contains("profile claims 4294967295 bytes"), "{err:?}");
        // A record cut by the end of the file is not this check's error:
        // it says where the whole records end.
        let mut cut = file(&[(0x01, [string(b"a"), string(b"b")].concat())]);
        cut.truncate(cut.len() - 3);
        assert_eq!(check(&cut), Ok(8));
    }

    #[test]
    fn a_footer_at_the_end_of_the_whole_records_of_a_cut_file_is_checked() {
        // A record (of an opcode mcap skips) whose body ends with a footer
        // and the end magic, then a record cut by the end of the file: the
        // readers hand mcap the bytes up to the cut, which end like a whole
        // file, and mcap reads the summary where that footer points.
        let header = [string(b"ros2msg"), string(b"openarm")].concat();
        let header_bytes = 9 + header.len();
        let mut body = vec![0u8; 40];
        // Where the footer points: 20 bytes into this record's body, a
        // "record" that claims a 2 GB string.
        let bogus_at = (MAGIC.len() + header_bytes + 9 + 20) as u64;
        body[20] = 0x01;
        body[21..29].copy_from_slice(&10u64.to_le_bytes());
        body[29..33].copy_from_slice(&0x7A75_0003u32.to_le_bytes());
        body.push(0x02);
        body.extend_from_slice(&20u64.to_le_bytes());
        body.extend_from_slice(&bogus_at.to_le_bytes());
        body.extend_from_slice(&0u64.to_le_bytes());
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend_from_slice(MAGIC);
        let mut bytes = file(&[(0x01, header), (0x80, body)]);
        let whole = bytes.len();
        // The cut record: 9 bytes that claim more than follows.
        bytes.push(0x05);
        bytes.extend_from_slice(&1000u64.to_le_bytes());
        bytes.extend_from_slice(&[0; 4]);
        let err = check(&bytes).unwrap_err();
        assert!(
            err.reason.contains(&format!("summary start points at byte {bogus_at}")),
            "{err:?}"
        );
        // The record that holds it is where the readers stop.
        assert_eq!(err.offset, MAGIC.len() + header_bytes);
        // Without the cut, the same bytes are refused the same way.
        assert!(check(&bytes[..whole]).is_err());
        // A footer that points at a record start is a footer like another.
        let mut fine = bytes.clone();
        let at = whole - MAGIC.len() - 20;
        fine[at..at + 8].copy_from_slice(&(MAGIC.len() as u64).to_le_bytes());
        assert_eq!(check(&fine), Ok(whole));
    }
}
