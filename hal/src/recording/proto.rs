//! Hand-rolled protobuf for the one message we record in protobuf:
//! `foxglove.CompressedImage`. Writing it by hand keeps a protobuf code
//! generator out of the build; the schema is four fields.

/// Protobuf full name of the image message (the MCAP schema name).
pub const COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";

// Wire types.
const VARINT: u8 = 0;
const LEN: u8 = 2;

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn put_tag(out: &mut Vec<u8>, field: u32, wire: u8) {
    put_varint(out, (u64::from(field) << 3) | u64::from(wire));
}

fn put_bytes(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    put_tag(out, field, LEN);
    put_varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

fn put_uint(out: &mut Vec<u8>, field: u32, v: u64) {
    put_tag(out, field, VARINT);
    put_varint(out, v);
}

fn varint_len(mut v: u64) -> usize {
    let mut n = 1;
    while v >= 0x80 {
        v >>= 7;
        n += 1;
    }
    n
}

/// Appends an encoded `foxglove.CompressedImage` to `out` (reused by the caller,
/// so no allocation once it has grown to a frame's size).
pub fn encode_compressed_image(
    out: &mut Vec<u8>,
    timestamp_ns: u64,
    frame_id: &str,
    format: &str,
    data: &[u8],
) {
    let secs = timestamp_ns / 1_000_000_000;
    let nanos = timestamp_ns % 1_000_000_000;
    // google.protobuf.Timestamp { int64 seconds = 1; int32 nanos = 2; }
    let ts_len = 1 + varint_len(secs) + 1 + varint_len(nanos);
    put_tag(out, 1, LEN);
    put_varint(out, ts_len as u64);
    put_uint(out, 1, secs);
    put_uint(out, 2, nanos);
    put_bytes(out, 4, frame_id.as_bytes());
    put_bytes(out, 2, data);
    put_bytes(out, 3, format.as_bytes());
}

/// A decoded `foxglove.CompressedImage`, borrowing from the message bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CompressedImageRef<'a> {
    pub timestamp_ns: u64,
    pub frame_id: &'a [u8],
    pub data: &'a [u8],
    pub format: &'a [u8],
}

fn get_varint(b: &[u8], pos: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*pos)?;
        *pos += 1;
        v |= u64::from(byte & 0x7f) << shift;
        if byte < 0x80 {
            return Some(v);
        }
    }
    None
}

/// Walks the fields of one protobuf message: (field number, wire type, value
/// as varint or as byte slice).
fn for_each_field<'a>(b: &'a [u8], mut f: impl FnMut(u32, u64, &'a [u8])) -> Option<()> {
    let mut pos = 0;
    while pos < b.len() {
        let tag = get_varint(b, &mut pos)?;
        let field = u32::try_from(tag >> 3).ok()?;
        match (tag & 7) as u8 {
            VARINT => {
                let v = get_varint(b, &mut pos)?;
                f(field, v, &[]);
            }
            LEN => {
                let n = usize::try_from(get_varint(b, &mut pos)?).ok()?;
                let s = b.get(pos..pos.checked_add(n)?)?;
                pos += n;
                f(field, 0, s);
            }
            1 => pos += 8,
            5 => pos += 4,
            _ => return None,
        }
    }
    (pos == b.len()).then_some(())
}

/// Parses a `foxglove.CompressedImage`; `None` when the bytes are not one.
pub fn decode_compressed_image(b: &[u8]) -> Option<CompressedImageRef<'_>> {
    let mut img = CompressedImageRef::default();
    let mut ts: Option<&[u8]> = None;
    for_each_field(b, |field, _, s| match field {
        1 => ts = Some(s),
        2 => img.data = s,
        3 => img.format = s,
        4 => img.frame_id = s,
        _ => {}
    })?;
    if let Some(ts) = ts {
        let (mut secs, mut nanos) = (0u64, 0u64);
        for_each_field(ts, |field, v, _| match field {
            1 => secs = v,
            2 => nanos = v,
            _ => {}
        })?;
        img.timestamp_ns = secs.saturating_mul(1_000_000_000).saturating_add(nanos);
    }
    Some(img)
}

// descriptor.proto field numbers and enum values we need.
const FIELD_LABEL_OPTIONAL: u64 = 1;
const TYPE_INT64: u64 = 3;
const TYPE_INT32: u64 = 5;
const TYPE_STRING: u64 = 9;
const TYPE_MESSAGE: u64 = 11;
const TYPE_BYTES: u64 = 12;

fn field_descriptor(name: &str, json: &str, number: u64, ty: u64, type_name: &str) -> Vec<u8> {
    let mut f = Vec::new();
    put_bytes(&mut f, 1, name.as_bytes());
    put_uint(&mut f, 3, number);
    put_uint(&mut f, 4, FIELD_LABEL_OPTIONAL);
    put_uint(&mut f, 5, ty);
    if !type_name.is_empty() {
        put_bytes(&mut f, 6, type_name.as_bytes());
    }
    put_bytes(&mut f, 10, json.as_bytes());
    f
}

fn message_descriptor(name: &str, fields: &[Vec<u8>]) -> Vec<u8> {
    let mut m = Vec::new();
    put_bytes(&mut m, 1, name.as_bytes());
    for f in fields {
        put_bytes(&mut m, 2, f);
    }
    m
}

fn file_descriptor(name: &str, package: &str, deps: &[&str], message: &[u8]) -> Vec<u8> {
    let mut file = Vec::new();
    put_bytes(&mut file, 1, name.as_bytes());
    put_bytes(&mut file, 2, package.as_bytes());
    for d in deps {
        put_bytes(&mut file, 3, d.as_bytes());
    }
    put_bytes(&mut file, 4, message);
    put_bytes(&mut file, 12, b"proto3");
    file
}

/// The `google.protobuf.FileDescriptorSet` MCAP stores as the image schema.
pub fn compressed_image_descriptor_set() -> Vec<u8> {
    let timestamp = file_descriptor(
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        &[],
        &message_descriptor(
            "Timestamp",
            &[
                field_descriptor("seconds", "seconds", 1, TYPE_INT64, ""),
                field_descriptor("nanos", "nanos", 2, TYPE_INT32, ""),
            ],
        ),
    );
    let image = file_descriptor(
        "foxglove/CompressedImage.proto",
        "foxglove",
        &["google/protobuf/timestamp.proto"],
        &message_descriptor(
            "CompressedImage",
            &[
                field_descriptor(
                    "timestamp",
                    "timestamp",
                    1,
                    TYPE_MESSAGE,
                    ".google.protobuf.Timestamp",
                ),
                field_descriptor("frame_id", "frameId", 4, TYPE_STRING, ""),
                field_descriptor("data", "data", 2, TYPE_BYTES, ""),
                field_descriptor("format", "format", 3, TYPE_STRING, ""),
            ],
        ),
    );
    let mut set = Vec::new();
    put_bytes(&mut set, 1, &timestamp);
    put_bytes(&mut set, 1, &image);
    set
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_round_trips() {
        let mut buf = Vec::new();
        let data: Vec<u8> = (0..=255).cycle().take(1000).collect();
        encode_compressed_image(&mut buf, 12_345_678_901, "cam3", "jpeg", &data);
        let img = decode_compressed_image(&buf).unwrap();
        assert_eq!(img.timestamp_ns, 12_345_678_901);
        assert_eq!(img.frame_id, b"cam3");
        assert_eq!(img.format, b"jpeg");
        assert_eq!(img.data, &data[..]);
    }

    #[test]
    fn garbage_is_rejected() {
        assert!(decode_compressed_image(&[0x0a, 0xff]).is_none());
        assert!(decode_compressed_image(&[0x0f]).is_none());
    }

    #[test]
    fn descriptor_set_parses_as_protobuf() {
        let set = compressed_image_descriptor_set();
        let mut files = 0;
        for_each_field(&set, |f, _, s| {
            assert_eq!(f, 1);
            assert!(!s.is_empty());
            files += 1;
        })
        .unwrap();
        assert_eq!(files, 2);
    }
}
